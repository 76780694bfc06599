"""The host's serial code path (flowgraph_nodes.live: the sim:// back-end, the link, the nodes) against the real
firmware in the emulator.

tests/test_firmware.py checks the firmware with its own framing helper; these
tests check that the link the nodes use works against it: handshake, targets
reached (STEP pulses counted by the harness), clamping, reports carrying the
distance the sensor feeder simulates, and a graph closing the loop.  Polling
with generous deadlines, never fixed sleeps.
"""
from __future__ import annotations

import time

import pytest

pytest.importorskip("serial")

import flowgraph  # noqa: E402
from flowgraph_nodes.live import backends  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.emulator]

why = backends.missing("sim")
if why:
    pytest.skip(f"emulated board unavailable: {why}", allow_module_level=True)


from polling import wait_until as _wait_until  # noqa: E402


def wait_until(pred, timeout=20.0, what="condition"):
    return _wait_until(pred, timeout, what)

@pytest.fixture
def link():
    lk = backends.open_link("sim")
    try:
        assert lk.wait_connected(20.0)
        yield lk
    finally:
        lk.close()


def test_handshake_and_target_reached_in_step_pulses(link):
    assert link.ping() < 1.0
    link.set_target([400, -250, 120])
    wait_until(lambda: link.board.steps() == (400, -250, 120), what="STEP counts equal to the targets")
    wait_until(lambda: link.target_acked, what="the target acknowledged")


def test_clamped_target_reported_by_the_board(link):
    reply = link.call("L", 1, -100, 100, 4000, 20000)
    assert reply.ok
    link.set_target([0, 500, 0])
    wait_until(lambda: link.board.steps()[1] == 100, what="axis 1 held at its limit")


def test_reports_carry_the_simulated_distance(link):
    seen = []
    link.add_listener(lambda msg: seen.append(msg) if type(msg).__name__ == "Report" else None)
    link.subscribe(20)
    wait_until(lambda: len(seen) >= 5, what="five reports")
    expected, _ = link.board.feeder.sense(link.board.steps())
    last = seen[-1]
    assert last.distance_mm > 0     # the default obstacle is in range of the straight arm
    # the firmware's Sharp conversion of the feeder's voltage gives the simulated distance back
    assert last.distance_mm == pytest.approx(expected * 1000, rel=0.03)


def test_live_track_graph_closes_the_loop_on_the_emulator(tmp_path):
    import shutil
    from pathlib import Path

    src = Path(__file__).resolve().parents[1] / "graphs" / "live_track.yaml"
    shutil.copy(src, tmp_path / "live_track.yaml")
    from flowgraph.spec import read_graph

    spec = read_graph(tmp_path / "live_track.yaml")
    for ns in spec.nodes.values():
        if "device" in ns.params:
            ns.params["device"] = "sim"
    g = flowgraph.load(spec)
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            g.tick(0.02)
            time.sleep(0.02)
            d = g.outputs["distance"]
            if d and abs(d - 0.32) < 0.01:
                break
        assert abs(g.outputs["distance"] - 0.32) < 0.01, g.outputs
        assert g.outputs["state"] == "connected"
    finally:
        g.close()


def _names(link):
    return [e.name for e in link.events_since(0)]


def test_reset_after_replug_restores_the_positions_and_never_moves_twice(link, caplog):
    """Issue 13: after unplug and replug the Uno restarts at 0; the link must not drive the axes again."""
    link.subscribe(20)
    link.set_target([2000, -1000, 500])
    wait_until(lambda: link.board.steps() == (2000, -1000, 500), what="the first target")
    wait_until(lambda: link.health().rest_positions == (2000, -1000, 500), what="the board acknowledged at rest")
    boot = link.health().boot_id
    link.board.unplug()                               # the USB cable pulled
    wait_until(lambda: link.state == "disconnected", what="the link to notice")
    link.board.replug()                               # back, at a new pty path; the Uno resets when opened
    wait_until(lambda: link.state == "connected" and link.health().positions_known, what="reconnected, restored")
    wait_until(lambda: "resubscribed" in _names(link), what="reports subscribed again")
    time.sleep(0.3)                                   # time enough for a second trip, had the target gone first
    assert link.board.steps() == (2000, -1000, 500)   # the physical STEP count: no double move
    assert link.status().positions == (2000, -1000, 500)
    health = link.health()
    assert health.healthy and health.boot_id != boot and health.resets == 1 and health.losses == 1
    c = link.snapshot().counters
    assert (c["reconnects"], c["resets"], c["restores"], c["resubscriptions"]) == (1, 1, 1, 1)
    assert _names(link)[-4:] == ["lost", "board_reset", "reconnected", "resubscribed"]
    reset = next(e for e in link.events_since(0) if e.name == "board_reset")
    assert "positions restored to [2000, -1000, 500]" in reset.detail and reset.level == "warning"
    logged = [r.getMessage() for r in caplog.records if r.name == "flowgraph.live"]
    assert any(" lost: " in m for m in logged) and any("board_reset" in m and "restored" in m for m in logged)
    # and the latest target still drives the axes from where they are
    link.set_target([2100, -1000, 500])
    wait_until(lambda: link.board.steps() == (2100, -1000, 500), what="a new target after the restore")


def test_replug_while_moving_sends_no_target_until_homed(link):
    link.set_target([20000, 0, 0])                    # five seconds away
    wait_until(lambda: link.board.steps()[0] > 300, what="axis 0 under way")
    link.board.unplug()                               # lost mid-move: nobody knows where it stops
    wait_until(lambda: link.state == "disconnected", what="the link to notice")
    link.board.replug()                               # (the MCU ran on until the re-open reset it)
    wait_until(lambda: link.state == "connected", what="reconnected")
    wait_until(lambda: "homing_required" in _names(link), what="homing required")
    health = link.health()
    assert not health.healthy and not health.positions_known and "declared at home" in health.problem
    held = link.board.steps()
    time.sleep(0.3)
    assert link.board.steps() == held                 # nothing moves after the reset
    with pytest.raises(Exception, match="positions are unknown"):
        link.request("T", 0, 0, 0)
    assert link.home().ok                             # the operator homed the axes where they are
    wait_until(lambda: link.board.steps() != held, what="the latest target, from the new home")
    assert link.health().positions_known


def test_non_finite_and_oversized_targets_are_refused_before_anything_is_sent(link, tmp_path):
    sent = link.snapshot().counters["sent"]
    for bad in ([1e20, 1e20, 1e20], [float("nan"), 0, 0], [2**31, 0, 0]):
        with pytest.raises(ValueError):
            link.set_target(bad)
    with pytest.raises(ValueError, match="int32"):
        link.request("T", 2**31, 0, 0)
    assert link.snapshot().counters["sent"] == sent and link.snapshot().target is None
    # within int32 the firmware clamps to travel, as the mock board does
    reply = link.call("T", 2**31 - 1, -2**31, 0)
    from flowgraph_nodes.live.mockboard import MockBoard
    from flowgraph_nodes.live.link import Link
    board = MockBoard().start()
    mock = Link(lambda: board.path, name="mock").start()
    try:
        assert mock.wait_connected(5.0)
        assert mock.call("T", 2**31 - 1, -2**31, 0).values == reply.values == ("3", "20000", "-20000", "0")
    finally:
        mock.close()
        board.stop()
    link.call("S")


def test_an_oversized_target_in_a_graph_is_a_node_error_and_the_link_stays_up():
    g = flowgraph.load({
        "flowgraph": 1, "name": "huge",
        "nodes": {"target": {"type": "core.value", "params": {"value": [1e20, 1e20, 1e20]}},
                  "out": {"type": "serial.out", "params": {"device": "sim://huge"}, "in": {"steps": "target.value"}}},
        "outputs": {"state": "out.state"},
    })
    try:
        from flowgraph_nodes.live.sharing import shared_links
        link = shared_links["sim://huge"]
        assert link.wait_connected(20.0)
        boot = link.health().boot_id
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            g.tick(0.02)
            time.sleep(0.02)
        st = g.status("out")
        assert st.state == "error" and "int32" in st.message and "nothing sent" in st.message
        c = link.snapshot().counters
        assert c["reconnects"] == 0 and c["losses"] == 0 and link.health().boot_id == boot   # never reset
        assert link.board.steps() == (0, 0, 0)
        g.set("target.value", [float("nan"), 0, 0])
        g.tick(0.02)
        assert "finite" in g.status("out").message
        g.set("target.value", [100, 0, 0])
        tick = lambda: (g.tick(0.02), g.status("out").state == "ok" and link.board.steps() == (100, 0, 0))[1]
        wait_until(tick, what="a good target after the bad ones")
    finally:
        g.close()


def test_a_board_lost_for_good_is_reported_and_fails_the_close(caplog):
    g = flowgraph.load({
        "flowgraph": 1, "name": "lost",
        "nodes": {"target": {"type": "core.value", "params": {"value": [50, 0, 0]}},
                  "out": {"type": "serial.out", "params": {"device": "sim://lost"}, "in": {"steps": "target.value"}}},
        "outputs": {"state": "out.state", "events": "out.events", "errors": "out.errors"},
    })
    try:
        from flowgraph_nodes.live.sharing import shared_links
        link = shared_links["sim://lost"]
        wait_until(lambda: (g.tick(0.02), link.board.steps() == (50, 0, 0))[1], what="the target")
        link.board.unplug()
        wait_until(lambda: (g.tick(0.02), g.outputs["state"] == "disconnected")[1], what="the loss, on the outputs")
        warnings = g.status("out").warnings
        assert any(" lost: link lost" in w for w in warnings) and g.outputs["errors"] >= 1
        assert link.snapshot().counters["losses"] == 1
        assert any(r.name == "flowgraph.live" and " lost: " in r.getMessage() for r in caplog.records)
    finally:
        g.close()
    assert any(w.startswith("close failed: LinkError: the link ended unhealthy: sim://lost: disconnected since")
               for w in g.status("out").warnings)


def test_the_version_1_firmware_in_the_emulator_is_refused_naming_the_firmware_to_flash(tmp_path):
    """The real version 1 sketch (tests/fixtures/flowgraph_fw_v1, the firmware before protocol v2),
    built and run in simavr: the host refuses it, names the firmware to flash, and sends it nothing."""
    import subprocess
    from pathlib import Path

    from flowgraph_firmware.sim import fgsim
    from flowgraph_nodes.live.link import Link, LinkError, VersionMismatch

    root = Path(__file__).resolve().parent.parent
    sketch = root / "tests" / "fixtures" / "flowgraph_fw_v1" / "flowgraph_fw_v1.ino"
    subprocess.run(["bash", str(root / "firmware" / "build.sh"), str(sketch), str(tmp_path)], check=True,
                   capture_output=True, timeout=300)
    with fgsim.EmulatedBoard(elf=tmp_path / "flowgraph_fw_v1.ino.elf") as sim:
        before = sim.steps()
        link = Link(lambda: sim.pty, name="old-board", wait_banner=True)
        try:
            link.start()
            with pytest.raises(VersionMismatch) as info:
                link.wait_connected(20.0)
            msg = str(info.value)
            assert "protocol version mismatch" in msg and "host speaks protocol version 2" in msg
            assert "(flowgraph-fw 1.0.0) speaks protocol version 1" in msg
            assert "firmware/flowgraph_fw" in msg and "bash firmware/build.sh" in msg
            assert link.state == "error"
            with pytest.raises(LinkError, match="not connected"):
                link.request("T", 100, 100, 100)
            time.sleep(0.3)
            assert sim.steps() == before                 # not one step pulse
        finally:
            link.close()


def test_a_live_log_on_the_emulated_board_survives_a_watch_reload(tmp_path):
    """``flowgraph run --watch`` of a graph reading the emulated board into a CSV log: editing the
    log's header mid-run moves the new rows to log-2.csv and keeps every row of log.csv."""
    import os
    import signal
    import subprocess
    import sys
    import threading

    graph = tmp_path / "g.yaml"
    graph.write_text(
        "flowgraph: 1\n"
        "nodes:\n"
        "  sense: {type: sensor.in, params: {device: sim, period_ms: 20}}\n"
        "  clock: {type: core.timer}\n"
        "  row: {type: core.expression, params: {expr: '[k, d]'}, in: {k: clock.ticks, d: sense.distance}}\n"
        "  log: {type: core.csv_write, params: {path: log.csv, header: [tick, distance], overwrite: true},"
        " in: {values: row.result}}\n"
        "run: {rate: 50}\n", encoding="utf-8")
    (tmp_path / "log.csv").write_text("tick,distance\n0,0.5\n", encoding="utf-8")   # a previous run's log
    p = subprocess.Popen([sys.executable, "-m", "flowgraph.cli", "run", str(graph), "--watch"], cwd=tmp_path,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                         env=dict(os.environ, PYTHONUNBUFFERED="1"))
    err: list[str] = []
    pump = threading.Thread(target=lambda: err.extend(p.stderr), daemon=True)
    pump.start()
    out, beside = tmp_path / "log.csv", tmp_path / "log-2.csv"

    def lines(path) -> int:
        return path.read_bytes().count(b"\n") if path.exists() else 0

    try:
        wait_until(lambda: lines(out) > 20 or p.poll() is not None, 60.0, "rows in log.csv")
        assert p.poll() is None, err
        graph.write_text(graph.read_text().replace("header: [tick, distance]", "header: [n, metres]"))
        stamp = graph.stat().st_mtime_ns + 10**9
        os.utime(graph, ns=(stamp, stamp))
        wait_until(lambda: lines(beside) > 10 or p.poll() is not None, 60.0, "rows in log-2.csv")
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=30) == 0, err
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    pump.join(10)
    old = out.read_text().splitlines()
    new = beside.read_text().splitlines()
    assert old[0] == "tick,distance" and new[0] == "n,metres"
    assert all(len(line.split(",")) == 2 for line in old[1:] + new[1:])     # no truncated line
    ticks = [int(float(line.split(",")[0])) for line in old[1:] + new[1:]]
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))          # not one row lost, none twice
    distances = [float(line.split(",")[1]) for line in new[1:]]
    assert any(d > 0 for d in distances), "the emulated board's distance never reached the log"
