"""The live loop against the in-process mock board, through the real Link and pty code path.

No fixed sleeps: every wait is a poll with a generous deadline (``wait_until``).
"""
from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import flowgraph
from flowgraph_nodes.live import protocol as sp
from flowgraph_nodes.live.link import Link, LinkError, VersionMismatch
from flowgraph_nodes.live.mockboard import Axis, Kinematics, MockBoard
from flowgraph_nodes.live.sharing import shared_links
from flowgraph_nodes.live.world import raycast

ROOT = Path(__file__).resolve().parent.parent


from polling import wait_until as _wait_until  # noqa: E402


def wait_until(pred, timeout=5.0, what="condition"):
    return _wait_until(pred, timeout, what)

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
        return link
    yield make
    for link in links:
        link.close()


def connected(make_link, board, **kw):
    link = make_link(board, **kw)
    assert link.wait_connected(5.0)
    return link


def small_limits(link, lo=-400, hi=400):
    for k in range(3):
        link.call("L", k, lo, hi, 4000, 20000)


# -- handshake --------------------------------------------------------------------------------------
def test_handshake(board, make_link):
    link = connected(make_link, board)
    assert link.state == "connected" and board.handshaken
    boot = board.boot_id
    assert link.board_info == {"firmware": "flowgraph-fw", "version": "2.0.0-mock", "protocol": 2, "axes": 3,
                               "boot_id": boot, "positions_known": False}
    wait_until(lambda: link.banner is not None, what="the banner (printed when the port opens)")
    assert link.banner == sp.Banner("flowgraph-fw", "2.0.0-mock", 2, 3, boot)
    assert link.call("P").ok
    # a board that just started knows no positions: at the first connection they are taken as home (Z)
    health = link.health()
    assert health.healthy and health.positions_known and health.boot_id == boot and board.positions_known
    assert [e.name for e in link.events_since(0)] == ["homed"]


def test_a_version_1_board_is_refused_naming_the_firmware_to_flash():
    board = MockBoard(protocol_version=1).start()
    link = Link(lambda: board.path, name="old-board")
    try:
        link.start()
        with pytest.raises(VersionMismatch) as info:
            link.wait_connected(5.0)
        msg = str(info.value)
        assert "protocol version mismatch" in msg and "host speaks protocol version 2" in msg
        assert "(flowgraph-fw 1.0.0-mock) speaks protocol version 1" in msg
        assert "firmware/flowgraph_fw" in msg and "bash firmware/build.sh" in msg
        assert link.state == "error" and not board.handshaken and board.received == []
        assert link.counters["legacy_lines"] >= 2
        with pytest.raises(LinkError, match="not connected"):
            link.request("P")
    finally:
        link.close()
        board.stop()


def test_a_newer_board_is_refused_with_both_versions():
    board = MockBoard(protocol_version=3).start()
    link = Link(lambda: board.path, name="new-board")
    try:
        link.start()
        with pytest.raises(VersionMismatch) as info:
            link.wait_connected(5.0)
        msg = str(info.value)
        assert "host speaks protocol version 2" in msg and "speaks protocol version 3" in msg
        assert link.state == "error" and not board.handshaken
    finally:
        link.close()
        board.stop()


def test_commands_before_the_handshake_are_refused(board):
    import serial
    port = serial.serial_for_url(board.path, baudrate=115200, timeout=1.0)
    try:
        port.write(sp.command(1, "P"))
        lines = {sp.parse_line(port.readline()), sp.parse_line(port.readline())}
        assert lines == {sp.Banner("flowgraph-fw", "2.0.0-mock", 2, 3, board.boot_id),
                         sp.Reply(1, False, sp.ERR_NO_HANDSHAKE)}
        # a version 1 host's handshake is answered in version 1 framing, so that it reports a mismatch
        port.write(sp.frame("2 H 1", version=1))
        assert sp.parse_line(port.readline(), version=1) == sp.Reply(2, False, sp.ERR_VERSION)
    finally:
        port.close()


def test_the_line_is_paced_at_the_baud_rate(board):
    """A pty moves bytes at memory speed; the mock's line takes 10 bits a byte at 115200 baud each way,
    so 40 pings sent at once cannot all be answered before their replies' bytes have gone out."""
    import serial
    port = serial.serial_for_url(board.path, baudrate=115200, timeout=2.0)
    try:
        time.sleep(0.1)
        port.reset_input_buffer()
        commands = b"".join(sp.command(k, "P") for k in range(100, 140))
        replies = b"".join(sp.ok_line(k) for k in range(100, 140))     # no handshake: errs, but as long
        t0 = time.perf_counter()
        port.write(commands)
        got = [port.readline() for _ in range(40)]
        took = time.perf_counter() - t0
        assert all(got)
        assert took >= 0.9 * len(replies) * 10 / 115200     # a lower bound: a slow machine only adds to it
    finally:
        port.close()


def test_an_unpaced_mock_is_a_choice():
    with MockBoard(baudrate=0) as fast:
        assert fast.byte_time == 0.0


# -- motion -----------------------------------------------------------------------------------------
def test_targets_are_reached(board, make_link):
    link = connected(make_link, board)
    link.set_target([300, -200, 150])
    wait_until(lambda: board.positions == [300, -200, 150], what="motors at the target")
    wait_until(lambda: link.target_acked)
    assert link.clamp_mask == 0 and board.targets == [300, -200, 150]
    assert link.latency()["median"] < 0.05


def test_clamping_is_reported(board, make_link):
    link = connected(make_link, board)
    small_limits(link)
    link.set_target([1000, -50, -999])
    wait_until(lambda: link.target_acked)
    assert link.clamp_mask == 0b101 and board.targets == [400, -50, -400]
    wait_until(lambda: board.positions == [400, -50, -400], what="clamped target reached")


def test_motion_is_speed_and_acceleration_limited():
    a = Axis(max_speed=4000.0, accel=20000.0)
    a.target = 3000
    dt, t, vmax, prev_v = 0.001, 0.0, 0.0, 0.0
    while a.moving and t < 5:
        a.update(dt)
        t += dt
        vmax = max(vmax, abs(a.vel))
        assert abs(a.vel - prev_v) <= 20000.0 * dt * (2 if not a.moving else 1) + 1e-9
        prev_v = a.vel
    assert a.steps == 3000 and vmax <= 4000.0
    # trapezoid: 0.2 s up, 0.2 s down, (3000 - 800) / 4000 s cruise
    assert t == pytest.approx(0.4 + 2200 / 4000, abs=0.02)


@settings(max_examples=150, deadline=None)
@given(target=st.integers(-20000, 20000), start=st.integers(-20000, 20000),
       dts=st.lists(st.floats(1e-5, 0.2), min_size=1, max_size=60))
def test_motion_never_passes_its_target_whatever_the_callers_timing(target, start, dts):
    """A mock thread woken late (any dt up to 0.2 s) moves as the firmware's 1 ms planner: never past the target."""
    a = Axis(pos=float(start), target=target)
    lo, hi = min(start, target), max(start, target)
    for dt in dts * 20:
        a.update(dt)
        assert lo <= a.pos <= hi, (a.pos, a.vel)
        assert abs(a.vel) <= a.max_speed
        if not a.moving:
            break
    if a.moving:
        for _ in range(2000):
            a.update(0.05)
    assert a.steps == target and a.vel == 0.0 and not a.moving


def test_stop_and_emergency_stop(board, make_link):
    link = connected(make_link, board)
    link.set_target([20000, 0, 0])
    wait_until(lambda: board.positions[0] > 100)
    link.call("S")
    wait_until(lambda: not board.axes[0].moving, what="decelerated to rest")
    assert 100 < board.positions[0] < 20000
    link.estop()
    wait_until(lambda: link.counters["estop"] == 1)
    reply = link.call("T", 5, 5, 5)
    assert reply == sp.Reply(reply.seq, False, sp.ERR_ESTOP)
    status = link.status()
    assert status.flags & sp.FLAG_ESTOP and status.targets == tuple(board.positions)
    assert link.call("X").ok and link.call("T", 5, 5, 5).ok


# -- faults -----------------------------------------------------------------------------------------
def test_checksum_errors_are_retried(board, make_link):
    link = connected(make_link, board)
    board.corrupt_next_commands(2)
    link.set_target([120, 0, -120])
    wait_until(lambda: board.positions == [120, 0, -120], what="target reached despite corruption")
    assert link.counters["board_checksum_errors"] >= 2 and link.counters["retries"] >= 2
    board.corrupt_next_replies(1)
    assert link.call("P").ok                      # the reply was dropped: timeout, resent, answered
    assert link.counters["checksum_errors"] >= 1 and link.counters["timeouts"] >= 1


def test_garbage_bytes_are_survived(board, make_link):
    link = connected(make_link, board)
    board.send_garbage(b"\x00\xff\x13noise\nzz top*00\nr 1 2*11\n" + sp.frame("q what"))
    wait_until(lambda: link.counters["checksum_errors"] + link.counters["malformed"] >= 3)
    assert link.call("P").ok and link.state == "connected"
    # and garbage toward the board: it answers err - 1 and keeps going
    link._port.write(b"\x01\x02 nonsense\n")
    assert link.call("P").ok


def test_random_byte_faults_are_survived(make_link):
    board = MockBoard(corrupt_rate=0.01, drop_rate=0.01, seed=7).start()
    try:
        link = connected(make_link, board)
        for k in range(30):
            link.set_target([k, -k, 2 * k])
            link.call("P", timeout=5.0) if k % 10 == 0 else None
        wait_until(lambda: board.positions == [29, -29, 58], what="last target despite faults")
    finally:
        board.stop()


def test_watchdog_fires_after_host_silence(board, make_link):
    link = connected(make_link, board, keepalive=False, report_ms=0)
    link.call("W", 100)
    link.watchdog_ms = 100
    link.set_target([20000, 0, 0])
    wait_until(lambda: board.positions[0] > 50)
    link.target = None                                 # the host goes silent (no resume)
    wait_until(lambda: link.counters["watchdog"] == 1, what="watchdog event")
    wait_until(lambda: not board.axes[0].moving, what="decelerated and holding")
    assert board.watchdog_tripped and board.positions[0] < 20000
    assert link.status().flags & sp.FLAG_WATCHDOG
    assert link.call("T", 0, 0, 0).ok and not board.watchdog_tripped   # the next T clears it


def test_keepalive_feeds_the_watchdog(board, make_link):
    link = connected(make_link, board, watchdog_ms=100)
    sent = link.counters["sent"]
    wait_until(lambda: link.counters["sent"] >= sent + 4, what="keep-alive pings")
    assert link.counters["watchdog"] == 0 and not board.watchdog_tripped


def test_flow_control_keeps_64_bytes_at_most(board, make_link):
    link = connected(make_link, board)
    pending = [link.request("T", k, k, k) for k in range(40)]
    for p in pending:
        assert p.wait(5.0).ok
    assert 0 < link.peak_budget <= sp.RX_BUFFER


def test_latest_target_wins_when_the_link_is_slow(board, make_link):
    link = connected(make_link, board, flow="single")
    with link.lock:                                  # acks cannot be processed: the link is "slow"
        for k in range(100):
            link.set_target([k, k, k])
    wait_until(lambda: link.target_acked)
    sent = [args for _, letter, args in board.received if letter == "T"]
    assert len(sent) <= 2 and sent[-1] == (99, 99, 99)  # (the first), then only the latest
    assert board.targets == [99, 99, 99]


def test_port_vanishing_and_coming_back(board, make_link):
    link = connected(make_link, board)
    link.set_target([50, 50, 50])
    wait_until(lambda: link.target_acked)
    wait_until(lambda: link.health().rest_positions == (50, 50, 50), what="the board acknowledged at rest")
    old = board.path
    board.unplug()
    wait_until(lambda: link.state == "disconnected", what="disconnected")
    link.set_target([80, -80, 40])                    # the loop keeps going meanwhile
    with pytest.raises(LinkError):
        link.request("P")
    board.replug()
    assert board.path != old or board.path is not None
    wait_until(lambda: link.state == "connected", what="reconnected")
    wait_until(lambda: board.positions == [80, -80, 40], what="latest target re-sent and reached")
    # the board reset at the replug; the link restored (50, 50, 50) first: the arm went 30 steps, not 80
    assert board.physical_positions == [80, -80, 40]
    assert link.counters["reconnects"] == 1 and link.counters["resets"] == 1 and link.counters["restores"] == 1


# -- the nodes in a graph ---------------------------------------------------------------------------
def _graph(device, steps=(100, -100, 60), **sensor):
    return flowgraph.load({
        "flowgraph": 1, "name": "loop",
        "nodes": {
            "sense": {"type": "sensor.in", "params": {"device": device, **sensor}},
            "target": {"type": "core.value", "params": {"value": list(steps)}},
            "out": {"type": "serial.out", "params": {"device": device}, "in": {"steps": "target.value"}},
        },
        "outputs": {"distance": "sense.distance", "positions": "sense.positions", "stale": "sense.stale",
                    "age": "sense.age", "malformed": "sense.malformed", "reports": "sense.reports",
                    "state": "out.state", "acked": "out.acked", "counters": "out.counters",
                    "latency": "out.latency", "clamped": "out.clamped", "positions_known": "out.positions_known",
                    "events": "out.events"},
    })


def tick_until(g, pred, timeout=5.0, what="condition"):
    deadline = time.monotonic() + timeout
    while True:
        g.tick(0.02)
        if pred(g.outputs):
            return g.outputs
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}: {g.outputs}")
        time.sleep(0.002)


def test_graph_reports_become_sensor_outputs_with_staleness():
    g = _graph("mock:reports", stale_after=0.2)
    try:
        link = shared_links["mock:reports"]
        out = tick_until(g, lambda o: o["positions"].tolist() == [100, -100, 60] and o["acked"], what="target reached")
        assert out["state"] == "connected" and out["clamped"] == [False] * 3 and out["latency"] > 0
        assert not out["stale"] and out["age"] < 0.2 and out["reports"] > 0
        assert out["distance"] == pytest.approx(0.30, abs=0.02)   # plate 0.45 m up, tip near 0.15 m
        link.subscribe(0)                                         # reports stop: the data goes stale
        out = tick_until(g, lambda o: o["stale"], what="stale")
        assert out["age"] > 0.2
        link.board.send_garbage(b"r 1 2 3*00\n" + sp.frame("r 1 2 3"))
        out = tick_until(g, lambda o: o["malformed"] >= 2, what="malformed counted")
        assert g.problems == {}
    finally:
        g.close()
    assert "mock:reports" not in shared_links and link.state == "closed"


def test_graph_resumes_after_the_port_vanishes():
    g = _graph("mock:vanish", steps=(40, 40, 40))
    try:
        link = shared_links["mock:vanish"]
        tick_until(g, lambda o: o["acked"], what="first target acked")
        wait_until(lambda: link.health().rest_positions == (40, 40, 40), what="the board acknowledged at rest")
        link.board.unplug()
        tick_until(g, lambda o: o["state"] == "disconnected", what="disconnected")
        g.set("target.value", [-60, 30, 90])
        g.tick(0.02)
        link.board.replug()
        out = tick_until(g, lambda o: o["state"] == "connected" and o["positions"].tolist() == [-60, 30, 90],
                         what="reconnected, latest target reached")
        assert out["counters"]["reconnects"] == 1 and out["acked"] and out["positions_known"]
        assert link.board.physical_positions == [-60, 30, 90]
        out = tick_until(g, lambda o: g.problems == {}, what="the reset's warning gone with its compute")
    finally:
        g.close()


def test_graph_runs_paced_ticks():
    g = _graph("mock:paced")
    try:
        stats = g.run(ticks=10, rate=100)
        assert stats.ticks == 10 and g.outputs["state"] == "connected"
    finally:
        g.close()


def test_graph_version_mismatch_is_a_node_error(monkeypatch):
    real = MockBoard.__init__

    def old_board(self, *a, **kw):
        real(self, *a, **{**kw, "protocol_version": 1})
    monkeypatch.setattr(MockBoard, "__init__", old_board)
    g = _graph("mock:old")
    try:
        g.tick(0.02)
        st = g.status("out")
        assert st.state == "error" and "protocol version mismatch" in str(st.as_dict())
        assert "firmware/flowgraph_fw" in str(st.as_dict())
    finally:
        g.close()


# -- the sensor model and the CLI -------------------------------------------------------------------
def test_raycast_agrees_with_the_sphere_it_approximates():
    import trimesh
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.2)
    mesh.apply_translation([0, 0, 0.6])
    origin, direction = np.zeros(3), np.array([0.1, 0.0, 1.0]) / math.hypot(0.1, 1.0)
    d = raycast(mesh, origin, direction)
    b = direction @ np.array([0, 0, 0.6])          # the true sphere: t = b - sqrt(b^2 - |c|^2 + r^2)
    exact = b - math.sqrt(b * b - 0.36 + 0.04)
    assert exact <= d <= exact * 1.02                 # the facets lie just inside the sphere
    assert 0.39 < d < 0.42
    assert raycast(mesh, origin, [1.0, 0.0, 0.0]) == math.inf


def test_bending_changes_the_distance():
    kin = Kinematics()
    b = MockBoard(kinematics=kin)
    assert b.sense()[0] == pytest.approx(0.30, abs=1e-6)
    for a, s in zip(b.axes, (-400, 200, 200)):      # shorten tendon 0: bend toward it
        a.pos = float(s)
    tip, direction = kin.tip([-400, 200, 200])
    assert direction[0] > 0.1 and abs(direction[1]) < 1e-9
    assert b.sense()[0] > 0.30


@pytest.mark.slow
def test_mock_board_cli_prints_its_pty():
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from flowgraph_nodes.live.mockboard import main; "
                             "sys.exit(main(['--rate', '500']))"], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/")
        link = Link(path, name="cli").start()
        try:
            assert link.wait_connected(5.0) and link.call("P").ok
        finally:
            link.close()
    finally:
        proc.terminate()
        assert proc.wait(5.0) == 0
