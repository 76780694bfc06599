"""Shared links (flowgraph_nodes.live.sharing): one link per device, and conflicting link options refused.

Against mock boards; every wait polls (``wait_until``), no fixed sleeps.
"""
from __future__ import annotations

import pytest

import flowgraph
from flowgraph_nodes.live import sharing
from flowgraph_nodes.live.errors import LinkOptionsConflict
from flowgraph_nodes.live.sharing import SharedLinks, shared_links
from polling import wait_until


def tick_until(g, predicate, what):
    def ticked():
        g.tick(0.02)
        return predicate(g.outputs)
    return wait_until(ticked, what=what)


def _two_outs(device, left, right):
    """Two serial.out nodes on one device, with their own params (one graph)."""
    return flowgraph.load({
        "flowgraph": 1, "name": "two",
        "nodes": {
            "target": {"type": "core.value", "params": {"value": [10, 20, 30]}},
            "left": {"type": "serial.out", "params": {"device": device, **left}, "in": {"steps": "target.value"}},
            "right": {"type": "serial.out", "params": {"device": device, **right}, "in": {"steps": "target.value"}},
        },
        "outputs": {"left": "left.state", "right": "right.state"},
    })


def test_two_nodes_asking_for_different_options_get_an_error_naming_both():
    g = _two_outs("mock:conflict", {"ack_timeout": 0.1}, {"ack_timeout": 0.2})
    try:
        g.tick(0.02)
        status = {n: g.status(n) for n in ("left", "right")}
        failed = [n for n, st in status.items() if st.state == "error"]
        assert len(failed) == 1, {n: st.as_dict() for n, st in status.items()}
        message = str(status[failed[0]].as_dict())
        assert "'left'" in message and "'right'" in message
        assert "ack_timeout=0.1" in message and "ack_timeout=0.2" in message
        assert "mock:conflict" in message
        (ok,) = {"left", "right"} - set(failed)
        assert shared_links.holders("mock:conflict") == [ok]     # the refused node holds nothing
        tick_until(g, lambda out: out[ok] == "connected", "the other node connected")
    finally:
        g.close()
    assert "mock:conflict" not in shared_links


def test_two_nodes_asking_for_the_same_options_share_one_link():
    g = _two_outs("mock:same", {"ack_timeout": 0.1}, {"ack_timeout": 0.1})
    try:
        g.tick(0.02)
        assert g.problems == {}
        assert sorted(shared_links.holders("mock://same")) == ["left", "right"]
        link = shared_links["mock:same"]
        assert link.options["ack_timeout"] == 0.1
        tick_until(g, lambda out: (out["left"], out["right"]) == ("connected",) * 2, "both connected")
    finally:
        g.close()
    assert "mock:same" not in shared_links and link.snapshot().state == "closed"


def test_aliases_of_one_device_share_its_link():
    links = SharedLinks()
    a = links.acquire("mock:alias", owner="a")
    try:
        assert links.acquire("mock://alias", owner="b") is a
        assert "mock:alias" in links and "mock://alias" in links and links["mock:alias"] is a
        assert links.acquire("mock:other", owner="c") is not a
    finally:
        links.release(links["mock:other"], owner="c")
        links.release(a, owner="b")
        assert a.snapshot().state != "closed"          # one holder left
        links.release(a, owner="a")
    assert a.snapshot().state == "closed" and list(links) == []


@pytest.mark.parametrize("first", ["sensor", "out"])
def test_an_option_nobody_asked_for_yet_is_applied_whichever_node_comes_first(first):
    """sensor.in states no link option; serial.out's ack_timeout holds whatever the setup order."""
    links = SharedLinks()
    asks = {"sensor": {}, "out": {"ack_timeout": 0.07}}
    order = [first, ({"sensor", "out"} - {first}).pop()]
    held = [links.acquire("mock:order", owner=who, **asks[who]) for who in order]
    try:
        assert held[0] is held[1] and held[0].options["ack_timeout"] == 0.07
    finally:
        for who, link in zip(order, held):
            links.release(link, owner=who)


def test_a_conflict_is_with_the_holders_still_there():
    links = SharedLinks()
    a = links.acquire("mock:leave", owner="a", ack_timeout=0.1, flow="single")
    try:
        with pytest.raises(LinkOptionsConflict) as info:
            links.acquire("mock:leave", owner="b", ack_timeout=0.2, flow="count", retries=3)
        err = info.value
        assert (err.owner, err.owners) == ("b", ("a",))
        assert err.ours == {"ack_timeout": 0.2, "flow": "count"} and err.theirs == {"ack_timeout": 0.1, "flow": "single"}
        assert links.holders("mock:leave") == ["a"] and a.options["retries"] == 5    # nothing changed
        c = links.acquire("mock:leave", owner="c")                                     # asking nothing: fine
        links.release(a, owner="a")
        d = links.acquire("mock:leave", owner="d", ack_timeout=0.2)                   # 'a' left: no conflict
        assert c is d is a and a.options["ack_timeout"] == 0.2
        links.release(d, owner="d")
        links.release(c, owner="c")
    finally:
        if "mock:leave" in links:
            links.release(a, owner="a")
    assert a.snapshot().state == "closed"


def test_unknown_link_options_are_refused_before_anything_opens():
    links = SharedLinks(open_link=lambda *a, **k: pytest.fail("opened"))
    with pytest.raises(TypeError, match="not link options: speed"):
        links.acquire("mock:x", owner="a", speed=9600)


def test_a_closed_link_is_opened_again():
    link = sharing.acquire("mock:reopen", owner="a")
    link.close()                                       # closed under the registry's feet
    again = sharing.acquire("mock:reopen", owner="b")
    try:
        assert again is not link and again.wait_connected(5.0)
    finally:
        sharing.release(again, owner="b")
    assert "mock:reopen" not in shared_links


def test_the_conflict_error_survives_pickling():
    import pickle
    err = LinkOptionsConflict("mock", "b", ["a"], {"flow": "count"}, {"flow": "single"})
    back = pickle.loads(pickle.dumps(err))
    assert str(back) == str(err) and (back.owner, back.owners, back.ours) == ("b", ("a",), {"flow": "count"})
