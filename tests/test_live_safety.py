"""Issue 13, the live loop's safety, against the mock board (the emulator's side is in test_serial_sim.py and
test_firmware.py).

- a board that reset (a replug) has its positions restored before any target: no double move; and the
  reset is reported on the node, on stderr (with a time) and in a CSV log wired to ``serial.out.event``;
- after a reset with nothing to restore (the axes were moving), no target is sent until homed;
- targets that cannot be sent (non-finite, beyond int32) are refused on the node, nothing sent, no reconnect;
- a lost board is reported (events, counters, stderr) and, if still lost at the end, fails ``flowgraph run``;
- a corrupted echo or a lone forged status line cannot make the link move wrongly.

Every wait polls (``wait_until``); no fixed sleeps except to show that nothing happens.
"""
from __future__ import annotations

import csv
import io
import re
import threading
import time
from pathlib import Path

import pytest

import flowgraph
from flowgraph import cli
from flowgraph_nodes.live import protocol as sp
from flowgraph_nodes.live.link import Link, LinkError
from flowgraph_nodes.live.mockboard import MockBoard
from flowgraph_nodes.live.sharing import shared_links
from polling import wait_until

STAMP = r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d\.\d{3}"


@pytest.fixture
def board():
    b = MockBoard().start()
    yield b
    b.stop()


@pytest.fixture
def make_link():
    links = []

    def make(board, **kw):
        kw.setdefault("ack_timeout", 0.05)
        link = Link(lambda: board.path, name="test", **kw).start()
        link.board = board
        links.append(link)
        assert link.wait_connected(5.0)
        return link
    yield make
    for link in links:
        link.close()


def at_rest(link, target):
    link.set_target(target)
    wait_until(lambda: link.health().rest_positions == tuple(target), what=f"the board acknowledged {target} at rest")


def names(link):
    return [e.name for e in link.events_since(0)]


# -- the mock resets as an Uno does ---------------------------------------------------------------
def test_the_mock_board_resets_when_its_port_opens(board):
    import serial

    def session():
        port = serial.serial_for_url(board.path, baudrate=sp.BAUDRATE, timeout=1.0)
        banner = sp.parse_line(port.readline())
        port.write(sp.command(1, "H", 2))
        return port, banner, sp.parse_line(port.readline())

    port, banner, hello = session()
    assert hello.values[-1] == "0" and int(hello.values[-2]) == banner.boot_id        # positions unknown
    port.write(sp.command(2, "T", 100, 0, 0))
    assert sp.parse_line(port.readline()) == sp.Reply(2, False, sp.ERR_POSITIONS_UNKNOWN)
    port.write(sp.command(3, "Z") + sp.command(4, "T", 100, 0, 0))
    assert [sp.parse_line(port.readline()) for _ in range(2)] == [
        sp.Reply(3, True), sp.Reply(4, True, None, ("0", "100", "0", "0"))]
    wait_until(lambda: board.physical_positions == [100, 0, 0], what="the move")
    port.close()
    port, again, hello = session()                  # re-opened: the MCU reset
    try:
        assert again.boot_id == banner.boot_id + 1 and hello.values[-1] == "0"
        assert board.positions == [0, 0, 0] and board.physical_positions == [100, 0, 0]   # the arm stayed
    finally:
        port.close()


# -- reset after replug ---------------------------------------------------------------------------
def _loop_graph(device, tmp_path, steps=(2000, -1000, 500)):
    return flowgraph.load({
        "flowgraph": 1, "name": "loop",
        "nodes": {
            "clock": {"type": "core.timer"},
            "target": {"type": "core.value", "params": {"value": list(steps)}},
            "sense": {"type": "sensor.in", "params": {"device": device, "period_ms": 20}},
            "out": {"type": "serial.out", "params": {"device": device}, "in": {"steps": "target.value"}},
            "log": {"type": "core.csv_write",                 # an event log: one row per batch of events
                    "params": {"path": str(tmp_path / "log.csv"), "overwrite": True},
                    "in": {"values": "out.event_row"}},
        },
        "outputs": {"state": "out.state", "known": "out.positions_known", "events": "out.events",
                    "event": "out.event", "errors": "out.errors", "positions": "sense.positions",
                    "sensed_events": "sense.events"},
    })


def _tick_until(g, pred, warnings, what, timeout=10.0):
    def ticked():
        g.tick(0.02)
        warnings.extend(g.status("out").warnings)
        return pred(g.outputs)
    wait_until(ticked, timeout, what)
    return g.outputs


def test_reset_after_replug_restores_the_positions_and_reports_it_everywhere(tmp_path, caplog):
    g = _loop_graph("mock:replug", tmp_path)
    warnings: list[str] = []
    try:
        link = shared_links["mock:replug"]
        board = link.board
        _tick_until(g, lambda o: o["positions"].tolist() == [2000, -1000, 500], warnings, "the target reached")
        wait_until(lambda: link.health().rest_positions == (2000, -1000, 500), what="acknowledged at rest")
        board.unplug()
        _tick_until(g, lambda o: o["state"] == "disconnected", warnings, "the loss noticed")
        board.replug()
        out = _tick_until(g, lambda o: o["state"] == "connected" and o["known"], warnings, "reconnected and restored")
        _tick_until(g, lambda o: "resubscribed" in names(link), warnings, "reports again")
        time.sleep(0.2)
        out = _tick_until(g, lambda o: o["positions"].tolist() == [2000, -1000, 500], warnings, "reports")
        # the numbers: the arm stays at (2000, -1000, 500), not (4000, -2000, 1000)
        assert board.physical_positions == [2000, -1000, 500]
        assert [args for _, letter, args in board.received if letter == "A"] == [(2000, -1000, 500)]
        assert out["events"] >= 4 and out["sensed_events"] == out["events"] and out["errors"] >= 1
    finally:
        g.close()
    # on the node: warnings with their times
    assert any(re.search(STAMP + r" lost: link lost", w) for w in warnings)
    assert any(re.search(STAMP + r" board_reset: .*positions restored to \[2000, -1000, 500\]", w) for w in warnings)
    # on stderr: one log line per event, with its time
    logged = [r.getMessage() for r in caplog.records if r.name == "flowgraph.live"]
    for name in ("lost", "board_reset"):
        assert sum(bool(re.match(STAMP + f" mock:replug: {name}: ", m)) for m in logged) == 1, logged
    # in the CSV log: the events on the rows of the ticks they happened in
    rows = list(csv.DictReader(io.StringIO((tmp_path / "log.csv").read_text())))
    logged_events = "\n".join(r["event"] for r in rows)
    for name in ("homed", "lost", "board_reset", "reconnected", "resubscribed"):
        assert f"{name}: " in logged_events, name
    counts = [int(r["events"]) for r in rows]
    assert counts == sorted(set(counts)) and all(re.fullmatch(STAMP, r["time"]) for r in rows)


def test_reset_while_moving_sends_nothing_until_homed(board, make_link):
    link = make_link(board)
    link.set_target([20000, 0, 0])
    wait_until(lambda: board.physical_positions[0] > 300, what="under way")
    board.unplug()                                   # power lost mid-move: the axes stop somewhere
    wait_until(lambda: link.state == "disconnected")
    held = board.physical_positions
    board.replug()
    wait_until(lambda: "homing_required" in names(link) and link.state == "connected", what="homing required")
    health = link.health()
    assert health.state == "connected" and not health.healthy and not health.positions_known
    assert "no target is sent until the axes are declared at home" in health.problem
    time.sleep(0.3)
    assert board.physical_positions == held and not any(letter in "TA" for _, letter, _ in board.received[-3:])
    with pytest.raises(LinkError, match="positions are unknown"):
        link.request("T", 1, 2, 3)
    assert link.home().ok                             # homed by hand: the latest target goes out again
    wait_until(lambda: board.positions == [20000, 0, 0] or board.axes[0].moving, what="moving again")
    assert link.health().positions_known


def test_a_reset_under_an_open_port_is_noticed_by_its_banner(board, make_link):
    link = make_link(board)
    at_rest(link, [300, -300, 30])
    board.reset()                                    # the reset button (or a brown-out), the port stays open
    wait_until(lambda: link.snapshot().counters["restores"] == 1 and link.state == "connected", what="restored")
    assert link.status().positions == (300, -300, 30) and board.physical_positions == [300, -300, 30]
    assert names(link)[-3:] == ["lost", "board_reset", "reconnected"]


def test_the_node_warns_and_the_graph_close_fails_while_homing_is_needed(tmp_path):
    g = _loop_graph("mock:homing", tmp_path, steps=(20000, 0, 0))
    warnings: list[str] = []
    try:
        link = shared_links["mock:homing"]
        _tick_until(g, lambda o: link.board.physical_positions[0] > 300, warnings, "under way")
        link.board.unplug()
        _tick_until(g, lambda o: o["state"] == "disconnected", warnings, "the loss")
        link.board.replug()
        _tick_until(g, lambda o: o["state"] == "connected" and not o["known"], warnings, "homing required")
        g.tick(0.02)
        assert any(w.startswith("no target is sent:") for w in g.status("out").warnings)
    finally:
        g.close()
    assert any(w.startswith("close failed: LinkError: the link ended unhealthy") for w in g.status("out").warnings)


# -- homing: a board that just started, with `home: wait` ------------------------------------------
def _homing_graph(device, *, home="wait", sensor_home=None, declare=False, steps=(300, 0, 0)):
    return flowgraph.load({
        "flowgraph": 1, "name": "homing",
        "nodes": {
            "target": {"type": "core.value", "params": {"value": list(steps)}},
            "declare": {"type": "core.value", "params": {"value": declare}},
            "sense": {"type": "sensor.in", "params": {"device": device, "period_ms": 20,
                                                      "home": sensor_home or home}},
            "out": {"type": "serial.out", "params": {"device": device, "home": home},
                    "in": {"steps": "target.value", "declare_home": "declare.value"}},
        },
        "outputs": {"state": "out.state", "known": "out.positions_known", "acked": "out.acked",
                    "positions": "sense.positions", "event": "out.event"},
    })


def _sent(link, letter):
    return [args for _, l, args in link.board.received if l == letter]


def test_home_wait_sends_nothing_until_the_arm_is_declared_at_home(tmp_path):
    """`home: wait`: connected, but no Z and no target until declare_home rises; then Z, then the target."""
    g = _homing_graph("mock:wait-home")
    warnings: list[str] = []
    events: list[str] = []
    try:
        link = shared_links["mock:wait-home"]
        deadline = time.monotonic() + 0.5
        while time.monotonic() < deadline:          # nothing may happen: the positions are unknown
            g.tick(0.02)
            warnings.extend(g.status("out").warnings)
            time.sleep(0.01)
        assert g.outputs["state"] == "connected" and not g.outputs["known"] and not g.outputs["acked"]
        assert not _sent(link, "Z") and not _sent(link, "T") and not link.board.positions_known
        assert any(w.startswith("no target is sent:") for w in warnings)
        g.set("declare.value", True)                # the operator: the arm is at home now
        out = _tick_until(g, lambda o: events.append(o["event"]) or o["positions"].tolist() == [300, 0, 0],
                          warnings, "declared home, then the target reached")
        assert out["known"] and out["acked"] and len(_sent(link, "Z")) == 1
        assert any("declared at home" in e for e in events)
        g.tick(0.02)
        assert not any("declare_home" in w for w in g.status("out").warnings)
    finally:
        g.close()


def test_declare_home_true_from_the_start_declares_nothing(tmp_path):
    """Only a rise declares: a graph saved with declare_home true must not home a board on every start."""
    g = _homing_graph("mock:true-start", declare=True)
    try:
        link = shared_links["mock:true-start"]
        deadline = time.monotonic() + 0.4
        while time.monotonic() < deadline:
            g.tick(0.02)
            time.sleep(0.01)
        assert not g.outputs["known"] and not _sent(link, "Z") and not _sent(link, "T")
        g.set("declare.value", False)
        g.tick(0.02)
        g.set("declare.value", True)
        _tick_until(g, lambda o: o["positions"].tolist() == [300, 0, 0], [], "declared on the rise")
        assert len(_sent(link, "Z")) == 1
    finally:
        g.close()


def test_declaring_home_while_the_axes_move_is_refused_and_warned(tmp_path):
    g = _homing_graph("mock:moving-home", home="assume", steps=(20000, 0, 0))
    warnings: list[str] = []
    try:
        link = shared_links["mock:moving-home"]
        _tick_until(g, lambda o: link.board.physical_positions[0] > 300, warnings, "under way")
        g.set("declare.value", True)
        _tick_until(g, lambda o: any("declare_home: the board did not take" in w for w in warnings), warnings,
                    "the refusal")
        assert any("err 8" in w for w in warnings), warnings
        # nothing was re-zeroed: the move goes on to its target in the same frame
        _tick_until(g, lambda o: o["positions"].tolist() == [20000, 0, 0], warnings, "the target reached", 20.0)
        assert link.board.physical_positions[0] == pytest.approx(20000, abs=1)
    finally:
        g.close()


def test_one_board_cannot_both_wait_and_assume_home(tmp_path):
    g = _homing_graph("mock:home-conflict", home="wait", sensor_home="assume")
    try:
        g.tick(0.02)
        problems = {nid: st.message for nid, st in g.problems.items() if st.state == "error"}
        assert "out" in problems and "assume_home" in problems["out"] and "sense" in problems["out"], problems
    finally:
        g.close()


def test_run_home_wait_sets_every_live_node(tmp_path, capsys):
    path = tmp_path / "g.yaml"
    path.write_text("flowgraph: 1\nnodes:\n"
                    "  target: {type: core.value, params: {value: [5, 0, 0]}}\n"
                    "  sense: {type: sensor.in, params: {device: 'mock:run-home'}}\n"
                    "  out: {type: serial.out, params: {device: 'mock:run-home'}, in: {steps: target.value}}\n"
                    "outputs: {known: out.positions_known}\n")
    rc = cli.main(["run", str(path), "--home", "wait", "--ticks", "5", "--rate", "50"])
    out, err = capsys.readouterr()
    assert "known = False" in out, out + err
    assert rc == 1 and "positions" in err          # it ended unhealthy: no target could go out
    rc = cli.main(["run", str(path), "--home", "later", "--ticks", "1"])
    out, err = capsys.readouterr()
    assert rc == 2 and "home" in err and "'later'" in err, err


# -- targets that cannot be sent ------------------------------------------------------------------
def test_unsendable_targets_are_refused_on_the_caller_and_the_link_stays_up(board, make_link):
    link = make_link(board)
    resets = board.resets
    for bad in ([1e20, 1e20, 1e20], [float("inf"), 0, 0], [float("nan"), 0, 0], [2**31, 0, 0], [0.5, 0, 0], [1, 2]):
        with pytest.raises(ValueError):
            link.set_target(bad)
    with pytest.raises(ValueError, match="int32"):
        link.request("T", 10**20, 10**20, 10**20)
    with pytest.raises(ValueError, match="int32"):
        link.request("W", 2**40)
    time.sleep(0.3)
    assert not any(letter == "T" or args == (2**40,) for _, letter, args in board.received)
    assert link.snapshot().target is None
    assert link.state == "connected" and link.snapshot().counters["reconnects"] == 0 and board.resets == resets
    # what reaches the board beyond int32 is refused there as on the firmware; within it, clamped to travel
    assert link.call("T", 2**31 - 1, -2**31, 0).values == ("3", "20000", "-20000", "0")
    errors = board.counters["errors"]
    with link.lock:
        link._port.write(sp.frame("77 T 2147483648 0 0"))      # as a host without these checks would
    wait_until(lambda: board.counters["errors"] == errors + 1, what="err 3 from the board")
    assert board.targets == [20000, -20000, 0]


def test_an_oversized_target_in_a_graph_is_a_node_error_nothing_sent(tmp_path):
    g = _loop_graph("mock:huge", tmp_path, steps=(1e20, 1e20, 1e20))
    try:
        link = shared_links["mock:huge"]
        resets = link.board.resets
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:          # the issue saw 7 reconnects in 3 s here
            g.tick(0.02)
            time.sleep(0.01)
        st = g.status("out")
        assert st.state == "error" and "int32" in st.message and "nothing sent" in st.message
        assert not any(letter == "T" for _, letter, _ in link.board.received)
        c = link.snapshot().counters
        assert c["reconnects"] == 0 and c["losses"] == 0 and link.board.resets == resets
        g.set("target.value", [10, 20, float("nan")])
        g.tick(0.02)
        assert g.status("out").state == "error" and "finite" in g.status("out").message
        g.set("target.value", [10, 20, 30])
        wait_until(lambda: (g.tick(0.02), g.outputs["positions"].tolist() == [10, 20, 30])[1], what="a good target")
        assert g.outputs["errors"] >= 2                # the two refused targets are counted
    finally:
        g.close()


# -- corruption the CRC let through ---------------------------------------------------------------
class WrongEcho(MockBoard):
    """Acknowledges the first ``letter`` with other values in its echo (a line corrupted past the CRC)."""

    def __init__(self, letter, **kw):
        super().__init__(**kw)
        self.letter, self.lies = letter, 1

    def _execute(self, seq, letter, args):
        values = super()._execute(seq, letter, args)
        if letter == self.letter and self.lies:
            self.lies -= 1
            return (values[0], values[1] + 1, *values[2:])
        return values


def test_a_target_echo_that_differs_sends_the_target_again(make_link):
    board = WrongEcho("T").start()
    try:
        link = make_link(board)
        link.set_target([40, 50, 60])
        wait_until(lambda: link.target_acked, what="acknowledged after all")
        assert link.snapshot().counters["echo_mismatches"] == 1 and "echo_mismatch" in names(link)
        assert [args for _, letter, args in board.received if letter == "T"] == [(40, 50, 60), (40, 50, 60)]
    finally:
        board.stop()


def test_a_restore_whose_echo_differs_is_sent_again_before_any_target(make_link):
    board = WrongEcho("A").start()
    try:
        link = make_link(board)
        at_rest(link, [70, -70, 7])
        board.unplug()
        wait_until(lambda: link.state == "disconnected")
        board.replug()
        wait_until(lambda: link.state == "connected" and link.health().positions_known, what="restored")

        def after() -> list[str]:
            return [letter + str(args) for _, letter, args in board.received][4:]   # from the second handshake
        wait_until(lambda: "T(70, -70, 7)" in after(), what="the target sent again")   # the line is paced
        assert after()[:3] == ["H(2,)", "A(70, -70, 7)", "A(70, -70, 7)"]          # no target before the second A
        assert after().index("T(70, -70, 7)") > 2
        assert link.snapshot().counters["echo_mismatches"] == 1 and board.physical_positions == [70, -70, 7]
    finally:
        board.stop()


def test_a_lone_status_line_is_not_taken_for_the_rest_positions(board, make_link):
    link = make_link(board)
    at_rest(link, [50, 50, 50])
    board.send_garbage(sp.frame(f"s 1 999 999 999 999 999 999 {sp.FLAG_POSITIONS_KNOWN}"))
    wait_until(lambda: link.health().rest_positions != (50, 50, 50), what="the forged line seen")
    assert link.health().rest_positions is None       # one line disagreeing: nothing to restore from it
    wait_until(lambda: link.health().rest_positions == (50, 50, 50), what="two real lines agree again")


# -- board loss and the exit code of flowgraph run ------------------------------------------------
GRAPH = """\
flowgraph: 1
name: loss
nodes:
  clock: {{type: core.timer}}
  target: {{type: core.value, params: {{value: [100, -50, 20]}}}}
  sense: {{type: sensor.in, params: {{device: "{device}", period_ms: 20}}}}
  out: {{type: serial.out, params: {{device: "{device}"}}, in: {{steps: target.value}}}}
  log: {{type: core.csv_write, params: {{path: log.csv, header: [time, events, event], overwrite: true}}, in: {{values: out.event_row}}}}
outputs: {{state: out.state, errors: out.errors, events: out.events}}
run: {{ticks: {ticks}, rate: 50}}
"""


def _run_with(tmp_path, device, ticks, meddle):
    path = tmp_path / "loss.yaml"
    path.write_text(GRAPH.format(device=device, ticks=ticks))
    done = threading.Event()

    def helper():
        link = wait_until(lambda: shared_links.get(device), what="the run's link")
        wait_until(lambda: link.health().rest_positions == (100, -50, 20), what="the target held")
        meddle(link.board)
        done.set()
    t = threading.Thread(target=helper, daemon=True)
    t.start()
    rc = cli.main(["run", str(path)])
    t.join(5.0)
    assert done.is_set()
    return rc, list(csv.DictReader(io.StringIO((tmp_path / "log.csv").read_text())))


@pytest.mark.slow
def test_a_board_lost_for_good_is_reported_and_fails_the_run(tmp_path, capsys):
    rc, rows = _run_with(tmp_path, "mock:cli-lost", 100, lambda board: board.unplug())
    out, err = capsys.readouterr()
    assert rc == 1
    assert re.search(STAMP + r" mock:cli-lost: lost: link lost", err)
    assert "close failed: LinkError: the link ended unhealthy: mock:cli-lost: disconnected since" in err
    assert "state = disconnected" in out and not re.search(r"errors = 0\b", out)
    assert any(r["event"].startswith("lost: ") and re.fullmatch(STAMP, r["time"]) for r in rows)


@pytest.mark.slow
def test_a_board_back_in_time_is_reported_and_the_run_succeeds(tmp_path, capsys):
    def bounce(board):
        board.unplug()
        time.sleep(0.3)
        board.replug()
    rc, rows = _run_with(tmp_path, "mock:cli-back", 150, bounce)
    out, err = capsys.readouterr()
    assert rc == 0, err
    for name in ("lost", "board_reset", "reconnected"):
        assert re.search(STAMP + f" mock:cli-back: {name}: ", err), name
    assert re.search(r"reconnected after \d+\.\d s", err)
    assert "state = connected" in out
    events = "\n".join(r["event"] for r in rows)
    assert "lost: " in events and "board_reset: " in events and "reconnected: " in events


@pytest.mark.slow
def test_a_board_never_reached_fails_the_run(tmp_path, capsys):
    path = tmp_path / "absent.yaml"
    path.write_text(GRAPH.format(device=str(tmp_path / "no-such-port"), ticks=3).replace(
        "params: {device:", "params: {connect_timeout: 0.2, device:"))
    assert cli.main(["run", str(path)]) == 1
    assert "the link ended unhealthy" in capsys.readouterr().err


CLOSER = '''
from flowgraph import Input, Node, Output


class Fails(Node):
    """Passes x on; its close() fails."""
    type_name = "test.fails_to_close"
    x = Input(0.0)
    out = Output()

    def compute(self, x):
        return {"out": x}

    def close(self):
        raise RuntimeError("could not release the device")
'''


def test_a_node_whose_close_fails_fails_the_run(tmp_path, capsys):
    """The generic rule flowgraph run applies (nothing of robots in it)."""
    (tmp_path / "closer.py").write_text(CLOSER)
    (tmp_path / "g.yaml").write_text("flowgraph: 1\nnodes:\n  v: {type: core.value, params: {value: 1.5}}\n"
                                     "  n: {type: test.fails_to_close, in: {x: v.value}}\noutputs: {out: n.out}\n")
    assert cli.main(["run", str(tmp_path / "g.yaml"), "--nodes", str(tmp_path / "closer.py")]) == 1
    assert "close failed: RuntimeError: could not release the device" in capsys.readouterr().err
    assert Path(tmp_path / "g.yaml").exists()


@pytest.mark.slow
def test_an_oversized_target_fails_the_run_without_a_single_reconnect(tmp_path, capsys):
    """The issue's run: [1e20, 1e20, 1e20] into serial.out gave 7 reconnects in 3 s, errors = 0 and exit code 0."""
    path = tmp_path / "huge.yaml"
    path.write_text(GRAPH.format(device="mock:cli-huge", ticks=50))
    rc = cli.main(["run", str(path), "--set", "target.value=[1.0e+20, 1.0e+20, 1.0e+20]"])
    err = capsys.readouterr().err
    assert rc == 1
    assert "error: node 'out' (serial.out): ValueError: steps axis 0" in err and "int32" in err
    assert "nothing sent" in err and " lost: " not in err and "reconnected" not in err
