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


def test_port_vanishes_and_comes_back_and_the_target_is_resent(link):
    link.set_target([300, 0, -150])
    wait_until(lambda: link.board.steps() == (300, 0, -150), what="the first target")
    before = link.board.steps()
    link.board.unplug()                               # the USB cable pulled
    wait_until(lambda: link.state == "disconnected", what="the link to notice")
    link.board.replug()                               # back, at a new pty path; the Uno resets
    wait_until(lambda: link.state == "connected", what="the link to reconnect")
    # the board restarted at zero, and the link re-sent the latest target: it is driven there again
    wait_until(lambda: tuple(b - a for a, b in zip(before, link.board.steps())) == (300, 0, -150),
               what="the latest target re-sent after the reconnect")
    assert link.counters["reconnects"] >= 1
