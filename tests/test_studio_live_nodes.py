"""What ``flowgraph studio`` asks of the live nodes: serial.out's emergency_stop() and studio_info(),
sensor.in's studio_info(), against the in-process mock board."""
from __future__ import annotations

import time

import pytest

import flowgraph
from flowgraph_nodes.live.sharing import shared_links
from polling import wait_until


def _graph(device: str):
    return flowgraph.load({
        "flowgraph": 1,
        "nodes": {
            "sense": {"type": "sensor.in", "params": {"device": device}},
            "target": {"type": "core.value", "params": {"value": [100, -100, 60]}},
            "out": {"type": "serial.out", "params": {"device": device}, "in": {"steps": "target.value"}},
        },
    })


def tick_until(g, pred, timeout=5.0, what="condition"):
    deadline = time.monotonic() + timeout
    while True:
        g.tick(0.02)
        if pred():
            return
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.002)


def test_emergency_stop_sends_the_stop_and_holds_until_enable_goes_false_then_true():
    g = _graph("mock:studio-estop")
    out = g._instances["out"]
    try:
        link = shared_links["mock:studio-estop"]
        tick_until(g, lambda: g.get("out.acked"), what="first target acked")
        g.set("target.value", [20000, 0, 0])
        tick_until(g, lambda: link.snapshot().target == (20000, 0, 0), what="the far target sent")
        wait_until(lambda: link.status().positions[0] > 200, what="moving")
        out.emergency_stop()
        wait_until(lambda: link.status().flags & 1 == 0, what="decelerated to rest")
        stopped_at = link.status().positions[0]
        assert 200 < stopped_at < 20000
        g.set("target.value", [50, 50, 50])
        for _ in range(10):
            g.tick(0.02)
        assert link.snapshot().target == (20000, 0, 0)          # held: the new target did not go out
        assert any("emergency stop" in w for w in g.status("out").warnings)
        assert out.studio_info()["held"] is True
        g.set("out.enable", False)
        g.tick(0.02)
        g.set("out.enable", True)
        tick_until(g, lambda: link.snapshot().target == (50, 50, 50), what="released: the latest target sent")
        assert out.studio_info()["held"] is False
    finally:
        g.close()


def test_studio_info_of_serial_out_and_sensor_in():
    g = _graph("mock:studio-info")
    try:
        tick_until(g, lambda: g.get("out.acked") and g.get("sense.reports") > 0, what="acked and a report")
        tick_until(g, lambda: g._instances["out"].studio_info()["latency_ms"] is not None, what="a latency")
        info = g._instances["out"].studio_info()
        assert set(info) == {"state", "rate", "latency_ms", "errors", "held"}
        assert info["state"] == "connected" and info["errors"] == 0 and info["latency_ms"] > 0
        sense = g._instances["sense"].studio_info()
        assert set(sense) == {"distance", "temperature", "stale"}
        assert sense["distance"] == pytest.approx(g.get("sense.distance")) and sense["stale"] is False
        assert sense["temperature"] == pytest.approx(g.get("sense.temperature"))
    finally:
        g.close()


def test_the_sensor_view_is_the_ray_to_what_the_board_measures_and_the_simulated_obstacles():
    """sensor.in's view: the IR ray from the tip (the host's arm model at the reported positions) to the
    measured distance, and the mock board's obstacle, for the viewport."""
    import numpy as np

    from flowgraph_nodes.live.world import raycast

    g = _graph("mock:studio-view")
    try:
        tick_until(g, lambda: g.get("sense.reports") > 2 and g.get("sense.positions")[0] > 50, what="a bent arm")
        view = g.get("sense.view")
        geo = view.flowgraph_preview()
        (ray,) = geo["rays"]
        start, end = np.array(ray["from"]), np.array(ray["to"])
        assert np.linalg.norm(end - start) == pytest.approx(g.get("sense.distance"))
        tip, direction = view.kinematics.tip(view.positions)
        assert np.allclose(start, tip) and np.allclose((end - start) / np.linalg.norm(end - start), direction)
        # the ray ends on the plate the mock board measures against (its own raycast, to the mm)
        mesh, _ = view.obstacles[0]
        assert raycast(mesh, tip, direction) == pytest.approx(g.get("sense.distance"), abs=1.5e-3)
        assert len(geo["meshes"]) == 1 and len(geo["meshes"][0]["faces"]) == len(mesh.faces)
        g.tick(0.02)
        assert g.get("sense.view") is view or g.get("sense.view").positions != view.positions  # new only on change
    finally:
        g.close()
