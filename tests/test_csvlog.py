"""``core.csv_write`` in a live run (issue 13): truncated at most once per run and never by a reload,
a changed header starts a new file, a run killed early leaves the old log, and the tick does no file
I/O (a writer thread with a bounded queue; dropped rows counted and warned about).

The graphs here read their log after ``close()`` (or the node's ``flush()``): rows are written by
the writer thread, not by the tick.
"""
from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from flowgraph.spec import read_graph
from flowgraph_nodes.core import csvlog
from flowgraph_nodes.core.csvlog import CsvWrite

TIMEOUT = 30.0


def rows_of(path) -> list[list[str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.reader(fh))


def tick_rows(*ks: int) -> list[list[str]]:
    """The rows ``[n, n * 2]`` of ticks ``ks`` as the log holds them (the formula gives floats)."""
    return [[f"{float(k)}", f"{2.0 * k}"] for k in ks]


def ticking(path, *, header="[n, twice]", extra="", expr="[n, n * 2]") -> str:
    """A timer-driven graph: one new row per tick."""
    return f"""
        nodes:
          t: {{type: core.timer}}
          row: {{type: core.expression, params: {{expr: "{expr}"}}, in: {{n: t.ticks}}}}
          w: {{type: core.csv_write, params: {{path: {str(path)!r}, header: {header}{extra}}}, in: {{values: row.result}}}}
        """


def instance(g, node_id="w") -> CsvWrite:
    return g._instances[node_id]


def warnings_while(g, ticks: int, node_id="w") -> list[str]:
    """Run ``ticks`` ticks one by one; every warning the node showed."""
    seen = []
    for _ in range(ticks):
        g.run(ticks=1, dt=0.1)
        seen += g.status(node_id).warnings
    return seen


class Gate:
    """Stands in for the log file: records which thread does what; ``write`` waits while the gate is shut."""

    def __init__(self, monkeypatch, *, fail: Exception | None = None):
        self.calls: list[tuple[str, str]] = []
        self.open_gate = threading.Event()
        self.open_gate.set()
        self.fail = fail
        real = csvlog._open_log
        monkeypatch.setattr(csvlog, "_open_log", lambda path: _Recorded(real(path), self))

    def writes(self) -> int:
        return sum(1 for what, _ in self.calls if what == "write")

    def wait_for_writes(self, n: int) -> None:
        """Until the writer has called ``write`` ``n`` times (the last may be waiting at the gate)."""
        deadline = time.monotonic() + TIMEOUT
        while self.writes() < n:
            assert time.monotonic() < deadline, "the writer did not write"
            time.sleep(0.005)

    def shut(self) -> None:
        self.open_gate.clear()

    def release(self) -> None:
        self.open_gate.set()


class _Recorded:
    def __init__(self, fh, gate: Gate):
        self._fh, self._gate = fh, gate

    def write(self, data):
        self._gate.calls.append(("write", threading.current_thread().name))
        assert self._gate.open_gate.wait(TIMEOUT)
        if self._gate.fail is not None:
            raise self._gate.fail
        return self._fh.write(data)

    def __getattr__(self, name):
        attr = getattr(self._fh, name)

        def call(*args, **kw):
            self._gate.calls.append((name, threading.current_thread().name))
            return attr(*args, **kw)
        return call


@pytest.fixture(autouse=True)
def _fresh_run():
    """Each test is a run of its own: files it starts are forgotten after it."""
    yield
    csvlog.forget_started()


# --------------------------------------------------------------------------
# truncation: once per run, at the first row, never by a rebuild
# --------------------------------------------------------------------------

OLD = b"n,twice\r\n100,200\r\n101,202\r\n"


def test_overwrite_truncates_at_the_first_row_not_in_setup(load, tmp_path):
    out = tmp_path / "log.csv"
    out.write_bytes(OLD)
    g = load(ticking(out, extra=", overwrite: true"))
    assert out.read_bytes() == OLD                 # set up: nothing changed yet
    g.run(ticks=3, dt=0.1)
    g.close()
    assert rows_of(out) == [["n", "twice"]] + tick_rows(1, 2, 3)


def test_overwrite_truncates_once_per_run_never_on_a_rebuild(load, tmp_path):
    out = tmp_path / "log.csv"
    out.write_bytes(OLD)
    f = graph_file(tmp_path, ticking("log.csv", extra=", overwrite: true"))
    g = load(str(f))
    g.run(ticks=3, dt=0.1)
    # what --watch does on a save: read the file again and swap it in
    f.write_text(f.read_text().replace("overwrite: true", "overwrite: true, queue: 50"))
    changes = g.update(read_graph(str(f)))
    assert changes["added"] == ["w"]               # the log node was rebuilt, the timer kept
    g.run(ticks=2, dt=0.1)
    assert g.get("w.rows") == 2                    # rows of the rebuilt node
    g.set("w.queue", 60)                           # rebuilt once more
    g.run(ticks=1, dt=0.1)
    g.close()
    assert rows_of(out) == [["n", "twice"]] + tick_rows(*range(1, 7))


def test_a_second_graph_in_the_same_process_appends_until_forgotten(load, tmp_path):
    out = tmp_path / "log.csv"
    g = load(ticking(out, extra=", overwrite: true"))
    g.run(ticks=2, dt=0.1)
    g.close()
    g2 = load(ticking(out, extra=", overwrite: true"))
    g2.run(ticks=1, dt=0.1)
    g2.close()
    assert len(rows_of(out)) == 1 + 3              # once per run: the process is the run
    csvlog.forget_started(str(out))
    g3 = load(ticking(out, extra=", overwrite: true"))
    g3.run(ticks=1, dt=0.1)
    g3.close()
    assert rows_of(out) == [["n", "twice"]] + tick_rows(1)


def test_the_issue_scenario_header_edited_under_watch_keeps_the_log(load, tmp_path):
    """--watch wiped a live log: editing the header rebuilt the node and overwrite truncated its rows."""
    out = tmp_path / "log.csv"
    out.write_bytes(OLD)
    g = load(ticking(out, extra=", overwrite: true"))
    g.run(ticks=4, dt=0.1)
    assert instance(g).flush(TIMEOUT)
    before = out.read_bytes()
    assert rows_of(out)[-1] == tick_rows(4)[0]
    g.set("w.header", ["tick", "double"])          # the edit: a rebuild with another header
    seen = warnings_while(g, 3)
    g.close()
    assert out.read_bytes() == before              # the live log: every row kept
    beside = tmp_path / "log-2.csv"
    assert rows_of(beside) == [["tick", "double"]] + tick_rows(5, 6, 7)
    assert g.get("w.file") == str(beside)
    assert len(seen) == 1 and "differs from the one in log.csv ([n, twice])" in seen[0]
    assert str(beside) in seen[0]


# --------------------------------------------------------------------------
# a changed header starts a new file beside it
# --------------------------------------------------------------------------

def test_appending_with_another_header_starts_a_new_file_and_warns(load, tmp_path):
    out = tmp_path / "log.csv"
    out.write_bytes(b"a,b\r\n1,2\r\n")
    g = load(ticking(out))
    g.run(ticks=1, dt=0.1)
    st = g.status("w")
    assert st.state == "ok"
    assert st.warnings == [f"the header [n, twice] differs from the one in log.csv ([a, b]): "
                           f"writing {tmp_path / 'log-2.csv'} instead"]
    assert g.get("w.file") == str(tmp_path / "log-2.csv")
    g.run(ticks=1, dt=0.1)
    assert g.status("w").warnings == []            # said once
    g.close()
    assert out.read_bytes() == b"a,b\r\n1,2\r\n"
    assert rows_of(tmp_path / "log-2.csv") == [["n", "twice"]] + tick_rows(1, 2)

    csvlog.forget_started()                        # another run: it finds the file of its header
    g2 = load(ticking(out))
    g2.run(ticks=1, dt=0.1)
    assert g2.get("w.file") == str(tmp_path / "log-2.csv")
    g3 = load(ticking(tmp_path / "log.csv", header="[x]", expr="[n]"))
    g3.run(ticks=1, dt=0.1)
    assert g3.get("w.file") == str(tmp_path / "log-3.csv")
    g2.close()
    g3.close()
    assert rows_of(tmp_path / "log-2.csv") == [["n", "twice"]] + tick_rows(1, 2, 1)
    assert rows_of(tmp_path / "log-3.csv") == [["x"], ["1.0"]]


def test_the_same_header_appends_without_a_warning(load, tmp_path):
    out = tmp_path / "log.csv"
    out.write_bytes(b"n,twice\r\n0,0\r\n")
    g = load(ticking(out))
    assert warnings_while(g, 2) == []
    g.close()
    assert rows_of(out) == [["n", "twice"], ["0", "0"]] + tick_rows(1, 2)
    assert not (tmp_path / "log-2.csv").exists()


def test_mapping_keys_that_change_mid_run_switch_files(load, tmp_path):
    out = tmp_path / "log.csv"
    g = load(f"""
        nodes:
          v: {{type: core.value, params: {{value: {{t: 1, x: 2}}}}}}
          w: {{type: core.csv_write, params: {{path: {str(out)!r}}}, in: {{values: v.value}}}}
        """)
    g.solve()
    g.set("v.value", {"t": 2, "y": 3})
    g.solve()
    assert g.get("w.file") == str(tmp_path / "log-2.csv")
    assert "differs from the one in log.csv ([t, x])" in g.status("w").warnings[0]
    g.set("v.value", {"t": 3, "x": 4})
    g.solve()
    assert g.get("w.file") == str(out)
    assert g.status("w").warnings == ["the header [t, x] is log.csv's: writing it again"]
    g.close()
    assert rows_of(out) == [["t", "x"], ["1", "2"], ["3", "4"]]
    assert rows_of(tmp_path / "log-2.csv") == [["t", "y"], ["2", "3"]]


def test_a_file_without_a_line_end_gets_one_before_the_first_row(load, tmp_path):
    out = tmp_path / "log.csv"
    out.write_bytes(b"n,twice\r\n0,0")             # a line cut short by someone else
    g = load(ticking(out))
    g.run(ticks=1, dt=0.1)
    g.close()
    assert out.read_bytes() == b"n,twice\r\n0,0\r\n1.0,2.0\r\n"


def test_two_nodes_on_one_file_write_one_header(load, tmp_path):
    out = tmp_path / "log.csv"
    g = load(f"""
        nodes:
          t: {{type: core.timer}}
          row: {{type: core.expression, params: {{expr: "[n, n * 2]"}}, in: {{n: t.ticks}}}}
          a: {{type: core.csv_write, params: {{path: {str(out)!r}, header: [n, twice], overwrite: true}}, in: {{values: row.result}}}}
          b: {{type: core.csv_write, params: {{path: {str(out)!r}, header: [n, twice], overwrite: true}}, in: {{values: row.result}}}}
        """)
    g.run(ticks=5, dt=0.1)
    g.close()
    rows = rows_of(out)
    assert rows[0] == ["n", "twice"] and len(rows) == 11
    assert sorted(rows[1:]) == sorted(tick_rows(*range(1, 6)) * 2)


# --------------------------------------------------------------------------
# killed: before the first row the old log is intact; later, only whole lines
# --------------------------------------------------------------------------

SETUP_THEN_WAIT = """
import sys, time
import flowgraph
g = flowgraph.load(sys.argv[1])        # every node set up; no tick yet
print("ready", flush=True)
time.sleep(120)
"""


def graph_file(folder: Path, text: str) -> Path:
    f = folder / "g.yaml"
    f.write_text("flowgraph: 1\n" + textwrap.dedent(text).strip() + "\n")
    return f


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
@pytest.mark.parametrize("extra, header", [(", overwrite: true", "[n, twice]"), ("", "[other, columns]"),
                                           (", overwrite: true", "[other, columns]")])
def test_a_run_killed_before_its_first_row_leaves_the_old_log_byte_identical(tmp_path, extra, header):
    out = tmp_path / "log.csv"
    out.write_bytes(OLD)
    stamp = 1_600_000_000_000_000_000
    os.utime(out, ns=(stamp, stamp))
    f = graph_file(tmp_path, ticking("log.csv", header=header, extra=extra))
    p = subprocess.Popen([sys.executable, "-c", SETUP_THEN_WAIT, str(f)], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline() == "ready\n", p.stderr.read()
        p.send_signal(signal.SIGKILL)
        assert p.wait(timeout=TIMEOUT) == -signal.SIGKILL
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert out.read_bytes() == OLD
    assert out.stat().st_mtime_ns == stamp
    assert sorted(x.name for x in tmp_path.iterdir()) == ["g.yaml", "log.csv"]    # no new file either


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
@pytest.mark.slow
def test_a_run_killed_mid_run_leaves_only_whole_lines(tmp_path):
    out = tmp_path / "log.csv"
    f = graph_file(tmp_path, ticking("log.csv", header="[n, twice, third, big]",
                                     expr="[n, n * 2, n / 3, n * 1234567.891]"))
    p = subprocess.Popen([sys.executable, "-m", "flowgraph.cli", "run", str(f), "--ticks", "0", "--rate", "2000"],
                         cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + TIMEOUT
        while not out.exists() or out.read_bytes().count(b"\n") < 200:
            assert time.monotonic() < deadline and p.poll() is None, p.stderr.read() if p.poll() is not None else ""
            time.sleep(0.01)
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=TIMEOUT)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    data = out.read_bytes()
    assert data.endswith(b"\r\n")
    rows = rows_of(out)
    assert rows[0] == ["n", "twice", "third", "big"]
    assert all(len(r) == 4 and float(r[3]) == float(r[0]) * 1234567.891 for r in rows[1:])
    assert [float(r[0]) for r in rows[1:]] == [float(k) for k in range(1, len(rows))]


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
@pytest.mark.slow
def test_watch_reload_with_an_edited_header_keeps_the_live_log(tmp_path):
    """The issue's run, through ``flowgraph run --watch``: the edit moves the rows to log-2.csv."""
    out, beside = tmp_path / "log.csv", tmp_path / "log-2.csv"
    out.write_bytes(OLD)
    f = graph_file(tmp_path, ticking("log.csv", extra=", overwrite: true"))
    p = subprocess.Popen([sys.executable, "-m", "flowgraph.cli", "run", str(f), "--watch", "--rate", "50"],
                         cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                         env=dict(os.environ, PYTHONUNBUFFERED="1"))
    err: list[str] = []
    pump = threading.Thread(target=lambda: err.extend(p.stderr), daemon=True)
    pump.start()

    def wait(what, pred):
        deadline = time.monotonic() + TIMEOUT
        while not pred():
            assert time.monotonic() < deadline and p.poll() is None, f"waiting for {what}: {err}"
            time.sleep(0.01)

    def lines(path) -> int:
        return path.read_bytes().count(b"\n") if path.exists() else 0

    try:
        wait("rows in log.csv", lambda: lines(out) > 5 and rows_of(out)[1] == tick_rows(1)[0])
        text = f.read_text().replace("header: [n, twice]", "header: [tick, double]")
        f.write_text(text)
        stamp = f.stat().st_mtime_ns + 10**9
        os.utime(f, ns=(stamp, stamp))
        wait("rows in log-2.csv", lambda: lines(beside) > 3)
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=TIMEOUT) == 0, err
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    pump.join(TIMEOUT)
    old_rows, new_rows = rows_of(out), rows_of(beside)
    assert old_rows[0] == ["n", "twice"] and new_rows[0] == ["tick", "double"]
    ticks = [float(r[0]) for r in old_rows[1:] + new_rows[1:]]
    assert ticks == [float(k) for k in range(1, len(ticks) + 1)]     # not one row lost or truncated
    assert any("reloaded" in line and "rebuilt 1" in line for line in err), err
    assert any(line.startswith("warning: node 'w' (core.csv_write): the header [tick, double] differs from the one "
                               "in log.csv ([n, twice])") for line in err), err


# --------------------------------------------------------------------------
# the writer thread: no I/O in the tick, nothing lost at a normal end, drops counted
# --------------------------------------------------------------------------

def test_rows_survive_a_normal_close(load, tmp_path, monkeypatch):
    out = tmp_path / "log.csv"
    gate = Gate(monkeypatch)
    gate.shut()                                    # the writer is held up: every row waits in the queue
    g = load(ticking(out, extra=", queue: 5000"))
    g.run(ticks=300, dt=0.01)
    assert g.get("w.rows") == 300 and g.get("w.dropped") == 0
    threading.Timer(0.2, gate.release).start()
    g.close()                                      # drains the queue, then the writer stops
    rows = rows_of(out)
    assert rows == [["n", "twice"]] + tick_rows(*range(1, 301))
    assert g.problems == {}
    assert not [t for t in threading.enumerate() if t.name == "csv-w"]


EXIT_WITHOUT_CLOSE = """
import sys, time
import flowgraph
from flowgraph_nodes.core import csvlog

real = csvlog._open_log

class Slow:
    def __init__(self, fh):
        self.fh = fh
    def write(self, data):
        time.sleep(0.2)                  # a slow disk: rows are still queued when the script ends
        return self.fh.write(data)
    def __getattr__(self, name):
        return getattr(self.fh, name)

csvlog._open_log = lambda path: Slow(real(path))
g = flowgraph.load(sys.argv[1])
g.run(ticks=200, dt=0.01)
print(g.get("w.rows"), flush=True)       # and exit, without g.close()
"""


def test_a_script_that_never_closes_still_gets_every_row(tmp_path):
    f = graph_file(tmp_path, ticking("log.csv"))
    p = subprocess.run([sys.executable, "-c", EXIT_WITHOUT_CLOSE, str(f)], cwd=tmp_path,
                       capture_output=True, text=True, timeout=TIMEOUT)
    assert (p.returncode, p.stdout, p.stderr) == (0, "200\n", "")
    assert rows_of(tmp_path / "log.csv") == [["n", "twice"]] + tick_rows(*range(1, 201))


def test_the_tick_does_no_file_io(load, tmp_path, monkeypatch):
    out = tmp_path / "log.csv"
    out.write_bytes(OLD)
    gate = Gate(monkeypatch)
    g = load(ticking(out, extra=", overwrite: true"))
    gate.calls.clear()                             # setup opened the file: not a tick
    main = threading.current_thread().name
    opened: list[tuple[str, str]] = []
    watching = [True]

    def audit(event, args):
        if watching[0] and threading.current_thread().name == main and event in ("open", "os.truncate"):
            opened.append((event, str(args[0])))

    sys.addaudithook(audit)                        # cannot be removed: it goes quiet after the test
    try:
        g.run(ticks=50, dt=0.01)
    finally:
        watching[0] = False
    assert not [o for o in opened if str(tmp_path) in o[1]], opened
    assert instance(g).flush(TIMEOUT)
    assert gate.calls, "the writer wrote nothing"
    assert {thread for _, thread in gate.calls} == {"csv-w"}
    assert ("truncate", "csv-w") in gate.calls and ("write", "csv-w") in gate.calls
    g.close()
    assert len(rows_of(out)) == 51


def test_a_full_queue_drops_counts_and_warns_once_per_burst(load, tmp_path, monkeypatch):
    out = tmp_path / "log.csv"
    gate = Gate(monkeypatch)
    monkeypatch.setattr(csvlog, "_BURST_GAP", 0.0)   # every burst warned, however close together
    g = load(ticking(out, extra=", queue: 2"))
    gate.shut()
    g.run(ticks=1, dt=0.1)
    gate.wait_for_writes(1)                        # the writer holds row 1, stuck in write
    seen = warnings_while(g, 11)
    assert (g.get("w.rows"), g.get("w.dropped")) == (3, 9)     # rows 2 and 3 wait; 4 to 12 are dropped
    assert len(seen) == 1
    assert seen[0] == ("the log queue is full (2 rows waiting for the writer): dropping rows until it "
                       "catches up (1 dropped so far, see the output 'dropped')")
    gate.release()
    assert instance(g).flush(TIMEOUT)
    assert warnings_while(g, 1) == []              # a row got in: the burst is over
    assert (g.get("w.rows"), g.get("w.dropped")) == (4, 9)
    gate.shut()
    writes = gate.writes()
    g.run(ticks=1, dt=0.1)
    gate.wait_for_writes(writes + 1)
    seen = warnings_while(g, 9)
    assert len(seen) == 1 and "queue is full" in seen[0] and "(10 dropped so far" in seen[0]   # a new burst
    assert (g.get("w.rows"), g.get("w.dropped")) == (7, 16)
    gate.release()
    g.close()
    assert g.status("w").warnings == [f"16 row(s) did not reach {out} in this run (queue full or a failed write)"]
    assert rows_of(out) == [["n", "twice"]] + tick_rows(1, 2, 3, 13, 14, 15, 16)   # every accepted row


def test_bursts_close_together_are_warned_once(load, tmp_path, monkeypatch):
    """A writer that cannot keep up makes a burst of every batch: one warning, every drop counted."""
    out = tmp_path / "log.csv"
    gate = Gate(monkeypatch)
    g = load(ticking(out, extra=", queue: 1"))
    seen = []
    for burst in range(3):
        gate.shut()
        writes = gate.writes()
        g.run(ticks=1, dt=0.1)
        gate.wait_for_writes(writes + 1)
        seen += warnings_while(g, 4)               # 1 waits, 3 dropped
        gate.release()
        assert instance(g).flush(TIMEOUT)
    assert len(seen) == 1 and "queue is full (1 row waiting" in seen[0]
    assert (g.get("w.rows"), g.get("w.dropped")) == (6, 9)
    g.close()
    assert len(rows_of(out)) == 1 + 6


def test_a_failed_write_counts_its_rows_as_dropped_and_warns(load, tmp_path, monkeypatch):
    out = tmp_path / "log.csv"
    gate = Gate(monkeypatch, fail=OSError(28, "No space left on device"))
    g = load(ticking(out))
    g.run(ticks=1, dt=0.1)
    assert instance(g).flush(TIMEOUT)
    g.run(ticks=1, dt=0.1)                         # the writer's failure shows on the next compute
    st = g.status("w")
    assert st.state == "ok"
    assert st.warnings and st.warnings[0].startswith(f"writing {out} failed (OSError: [Errno 28] No space left")
    assert g.get("w.dropped") >= 1
    gate.fail = None                               # space again: the writer goes on
    assert instance(g).flush(TIMEOUT)
    g.run(ticks=1, dt=0.1)
    g.close()
    rows = rows_of(out)
    assert rows[0] == ["n", "twice"] and rows[-1] == tick_rows(3)[0]


def test_close_waits_a_bounded_time_for_a_stuck_writer(load, tmp_path, monkeypatch):
    out = tmp_path / "log.csv"
    gate = Gate(monkeypatch)
    monkeypatch.setattr(CsvWrite, "close_timeout", 0.2)
    g = load(ticking(out))
    gate.shut()
    g.run(ticks=5, dt=0.1)
    t0 = time.monotonic()
    g.close()
    assert time.monotonic() - t0 < 5.0
    (message,) = [w for w in g.status("w").warnings if "did not finish" in w]
    assert message.startswith("the writer did not finish within 0.2 s: ")
    gate.release()                                 # let the daemon thread end
    instance(g)._thread.join(TIMEOUT)


def test_queue_param_must_be_positive(load, tmp_path):
    g = load(ticking(tmp_path / "log.csv", extra=", queue: 0"))
    g.run(ticks=1, dt=0.1)
    st = g.status("w")
    assert st.state == "error" and "param 'queue' must be a whole number of rows, at least 1" in st.message


# --------------------------------------------------------------------------
# the module
# --------------------------------------------------------------------------

def test_the_node_lives_in_its_own_module():
    import flowgraph_nodes.core.nodes as core_nodes
    from flowgraph.registry import Registry

    nt = Registry.default().get("core.csv_write")
    assert nt.module == "flowgraph_nodes.core.csvlog"
    assert list(nt.params) == ["path", "header", "overwrite", "queue"]
    assert list(nt.outputs) == ["rows", "file", "dropped"]
    assert nt.params["queue"].default == 1000
    assert not hasattr(core_nodes, "CsvWrite")
