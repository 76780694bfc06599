"""The link's public snapshot (flowgraph_nodes.live.snapshot) and the nodes that read only it."""
from __future__ import annotations

import ast
import dataclasses
import math
import threading
from pathlib import Path

import pytest

from flowgraph_nodes.live import backends
from flowgraph_nodes.live import protocol as sp
from flowgraph_nodes.live.snapshot import COUNTERS, ERROR_COUNTERS, LinkSnapshot
from polling import wait_until

LIVE = Path(__file__).resolve().parents[1] / "nodes" / "live"
NODE_MODULES = ("serial_out.py", "sensor_in.py")


@pytest.mark.parametrize("name", NODE_MODULES)
def test_the_nodes_read_no_private_attribute_and_take_no_lock(name):
    """Only ``self._x`` of the node itself; never a link's ``._x`` or its ``lock``."""
    tree = ast.parse((LIVE / name).read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            own = isinstance(node.value, ast.Name) and node.value.id == "self"
            assert own or not node.attr.startswith("_"), f"{name}:{node.lineno} reads ._{node.attr[1:]}"
            assert "lock" not in node.attr.lower(), f"{name}:{node.lineno} touches {node.attr}"
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            assert not any(a.name.startswith("_") for a in node.names), f"{name}:{node.lineno} imports a private name"


def test_a_fresh_snapshot():
    s = LinkSnapshot(name="x")
    assert (s.state, s.connected, s.target_acked, s.errors) == ("connecting", False, False, 0)
    assert set(s.counters) == set(COUNTERS) and set(ERROR_COUNTERS) <= set(COUNTERS)
    assert s.report_age() == math.inf and math.isnan(s.latency.median)
    assert s.clamped == [False] * sp.AXES
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.clamp_mask = 1


def test_report_age_and_clamped():
    s = LinkSnapshot(name="x", report_monotonic=10.0, clamp_mask=0b101)
    assert s.report_age(now=10.5) == 0.5 and s.report_age(now=9.0) == 0.0
    assert s.clamped == [True, False, True]


def test_snapshots_are_consistent_while_the_link_works():
    """Taken under the link's lock: acked never exceeds sent, the counters never run backwards."""
    link = backends.open_link("mock:snapshots")
    try:
        assert link.wait_connected(5.0)
        stop = threading.Event()
        seen = []

        def reader():
            while not stop.is_set():
                seen.append(link.snapshot())
        t = threading.Thread(target=reader)
        t.start()
        try:
            for k in range(50):
                link.set_target([k, -k, k])
            wait_until(lambda: link.snapshot().target_acked and len(seen) > 20, what="the last target, read meanwhile")
        finally:
            stop.set()
            t.join()
        for a, b in zip(seen, seen[1:]):
            assert a.counters["acked"] <= a.counters["sent"]
            assert all(a.counters[k] <= b.counters[k] for k in COUNTERS)
        last = link.snapshot()
        assert last.target == last.acked_target == (49, -49, 49) and last.peak_budget <= sp.RX_BUFFER
        d = last.as_dict()
        assert d["state"] == "connected" and d["acked"] == last.counters["acked"] and d["latency_median_ms"] > 0
    finally:
        link.close()
    assert link.snapshot().state == "closed"
