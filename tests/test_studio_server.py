"""flowgraph studio's server and session, driven over HTTP and the websocket (pytest-aiohttp; no browser).

Fast tests use small graphs (hello.yaml, generated chains, a plugin node with emergency_stop());
the tests on graphs/live_track.yaml against the mock board take several seconds (the robot's
equilibrium, the IK table, the board's handshake) and are marked slow.
"""
from __future__ import annotations

import asyncio
import difflib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any, Callable

import pytest
from aiohttp import WSServerHandshakeError

from flowgraph.cli import main
from flowgraph.studio import roundtrip as rt
from flowgraph.studio.server import COOKIE, TOKEN_REFUSED, hub_of, make_app
from flowgraph.studio.session import Session

ROOT = Path(__file__).resolve().parent.parent
GRAPHS = ROOT / "graphs"
TOKEN = "test-token-0123456789abcdef"


# --------------------------------------------------------------------------- #
# Helpers
# --------------------------------------------------------------------------- #

@pytest.fixture
def vendor(tmp_path):
    """A stand-in node_modules: the three packages, and one package that must not be served."""
    root = tmp_path / "node_modules"
    for rel in ("three/build/three.module.js", "uplot/dist/uPlot.esm.js", "@comfyorg/litegraph/dist/litegraph.es.js",
                "secret/index.js"):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(f"// {rel}\n")
    return root


@pytest.fixture
def static(tmp_path):
    folder = tmp_path / "static"
    folder.mkdir()
    (folder / "index.html").write_text("<!doctype html><title>studio</title>\n")
    (folder / "studio.js").write_text("export const x = 1;\n")
    return folder


@pytest.fixture
def sessions():
    made: list[Session] = []

    def make(path, **kw) -> Session:
        s = Session(path, **kw)
        s.load()
        s.start()
        made.append(s)
        return s

    yield make
    for s in made:
        s.stop()


@pytest.fixture
def studio(aiohttp_client, sessions, vendor, static):
    """``await studio(path, **session options)`` -> (test client, session)."""
    async def make(path, max_rate=None, **kw):
        session = sessions(path, **kw)
        app = make_app(session, token=TOKEN, vendor=vendor, static=static, max_rate=max_rate)
        client = await aiohttp_client(app)
        return client, session
    return make


def copy_graph(tmp_path: Path, name: str) -> Path:
    dest = tmp_path / name
    shutil.copy(GRAPHS / name, dest)
    return dest


async def connect(client, **kw):
    ws = await client.ws_connect(f"/ws?token={TOKEN}", **kw)
    _BACKLOG.pop(id(ws), None)        # an earlier connection's leftovers, under a reused id
    return ws


#: per connection, the messages opening() passed over (ticks that came before the catalogue), read first
_BACKLOG: dict[int, list[dict[str, Any]]] = {}


async def receive(ws, want: Callable[[dict[str, Any]], bool], timeout: float = 10.0,
                  seen: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """The next message for which ``want`` is true (the others go to ``seen``)."""
    backlog = _BACKLOG.get(id(ws), [])
    while backlog:
        data = backlog.pop(0)
        if want(data):
            return data
        if seen is not None:
            seen.append(data)
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            raise AssertionError(f"no matching message within {timeout} s (saw {len(seen or [])} others)")
        msg = await ws.receive(timeout=left)
        assert msg.type.name == "TEXT", msg
        data = json.loads(msg.data)
        if want(data):
            return data
        if seen is not None:
            seen.append(data)


async def opening(ws, seen: list[dict[str, Any]] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """The registry and the first graph message (the graph comes first: the catalogue may still be
    loading); the ticks that came between go to ``seen``."""
    got: dict[str, dict[str, Any]] = {}
    skipped: list[dict[str, Any]] = []
    while len(got) < 2:
        m = await receive(ws, lambda m: m["type"] in ("registry", "graph") and m["type"] not in got, seen=skipped)
        got[m["type"]] = m
    if seen is not None:
        seen.extend(skipped)
    else:                     # a tick sent before the catalogue is not sent again: the next receive reads it
        _BACKLOG[id(ws)] = skipped
    return got["registry"], got["graph"]


def value_of(tick: dict[str, Any], key: str) -> Any:
    return tick.get("values", {}).get(key)


def changed_lines(before: str, after: str) -> list[tuple[str, str]]:
    """(old line, new line) of each line that differs; the files must have as many lines."""
    a, b = before.splitlines(), after.splitlines()
    out = []
    for op, i1, i2, j1, j2 in difflib.SequenceMatcher(None, a, b).get_opcodes():
        if op != "equal":
            out.append(("\n".join(a[i1:i2]), "\n".join(b[j1:j2])))
    return out


# --------------------------------------------------------------------------- #
# Token, Host and Origin
# --------------------------------------------------------------------------- #

ROUTES = ["/", "/static/studio.js", "/vendor/three/build/three.module.js", "/api/graph"]


async def test_every_route_refuses_a_missing_or_wrong_token(studio, tmp_path):
    client, _ = await studio(copy_graph(tmp_path, "hello.yaml"))
    for route in ROUTES + ["/ws"]:
        for query in ("", "?token=wrong", f"?token={TOKEN[:-1]}"):
            r = await client.get(route + query)
            assert r.status == 403, (route, query)
            assert await r.text() == TOKEN_REFUSED
        r = await client.get(route, cookies={COOKIE: "wrong"})
        assert r.status == 403
    for route in ROUTES:
        r = await client.get(f"{route}?token={TOKEN}")
        assert r.status == 200, route


async def test_the_websocket_handshake_needs_the_token(studio, tmp_path):
    client, _ = await studio(copy_graph(tmp_path, "hello.yaml"))
    for url in ("/ws", "/ws?token=nope"):
        with pytest.raises(WSServerHandshakeError) as info:
            await client.ws_connect(url)
        assert info.value.status == 403
    ws = await connect(client)
    registry, graph = await opening(ws)
    assert graph["file"].endswith("hello.yaml")
    await ws.close()


async def test_the_page_sets_an_http_only_strict_cookie_that_then_suffices(studio, tmp_path):
    client, _ = await studio(copy_graph(tmp_path, "hello.yaml"))
    r = await client.get(f"/?token={TOKEN}")
    assert r.status == 200
    cookie = r.headers["Set-Cookie"]
    assert f"{COOKIE}={TOKEN}" in cookie and "HttpOnly" in cookie and "SameSite=Strict" in cookie
    assert "Path=/" in cookie
    r = await client.get("/api/graph")            # the cookie jar sends it back
    assert r.status == 200
    ws = await client.ws_connect("/ws")
    await opening(ws)
    await ws.close()


async def test_a_foreign_origin_is_refused_and_the_own_one_accepted(studio, tmp_path):
    client, _ = await studio(copy_graph(tmp_path, "hello.yaml"))
    port = client.server.port
    for origin in ("http://evil.example", f"http://evil.example:{port}", "null", f"https://127.0.0.1:{port}"):
        r = await client.get(f"/api/graph?token={TOKEN}", headers={"Origin": origin})
        assert r.status == 403, origin
        with pytest.raises(WSServerHandshakeError) as info:
            await connect(client, origin=origin)
        assert info.value.status == 403
    for origin in (f"http://127.0.0.1:{port}", f"http://localhost:{port}"):
        r = await client.get(f"/api/graph?token={TOKEN}", headers={"Origin": origin})
        assert r.status == 200, origin
    ws = await connect(client, origin=f"http://127.0.0.1:{port}")
    await opening(ws)
    await ws.close()


async def test_a_foreign_host_header_is_refused(studio, tmp_path):
    client, _ = await studio(copy_graph(tmp_path, "hello.yaml"))
    port = client.server.port
    for host in ("evil.example", f"evil.example:{port}", "127.0.0.1", f"127.0.0.1:{port + 1}", f"localhost.evil:{port}"):
        r = await client.get(f"/api/graph?token={TOKEN}", headers={"Host": host})
        assert r.status == 403, host
    for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"[::1]:{port}"):
        r = await client.get(f"/api/graph?token={TOKEN}", headers={"Host": host})
        assert r.status == 200, host


async def test_vendor_serves_only_the_three_packages_and_nothing_outside_them(studio, tmp_path):
    client, _ = await studio(copy_graph(tmp_path, "hello.yaml"))
    for path in ("three/build/three.module.js", "uplot/dist/uPlot.esm.js", "@comfyorg/litegraph/dist/litegraph.es.js"):
        r = await client.get(f"/vendor/{path}?token={TOKEN}")
        assert r.status == 200, path
        assert await r.text() == f"// {path}\n"
    r = await client.get(f"/vendor/three/build/three.module.js?token={TOKEN}")
    assert r.headers["Content-Type"].split(";")[0] in ("text/javascript", "application/javascript")   # ES modules
    for path in ("secret/index.js", "three/../secret/index.js", "three/%2e%2e/secret/index.js",
                 "three", "threex/build/three.module.js"):
        r = await client.get(f"/vendor/{path}?token={TOKEN}")
        assert r.status == 404, path
    r = await client.get(f"/static/../static/index.html?token={TOKEN}")
    assert r.status in (200, 404)
    r = await client.get(f"/static/%2e%2e/node_modules/secret/index.js?token={TOKEN}")
    assert r.status == 404


# --------------------------------------------------------------------------- #
# The graph, live values, saving
# --------------------------------------------------------------------------- #

async def test_the_graph_message_has_the_files_nodes_and_wires(studio, tmp_path):
    path = copy_graph(tmp_path, "hello.yaml")
    client, session = await studio(path)
    ws = await connect(client)
    registry, graph = await opening(ws)
    types = {t["type"]: t for t in registry["types"]}
    assert {"core.value", "core.expression", "serial.out"} <= set(types)
    assert [p["name"] for p in types["core.value"]["inputs"]] == ["value"]
    assert set(types["core.value"]["inputs"][0]) >= {"name", "type", "doc", "unit", "default"}
    assert [p["name"] for p in types["serial.out"]["params"]][:1] == ["device"]
    assert [n["id"] for n in graph["nodes"]] == ["a", "b", "acc"]
    assert sorted((w["from"], w["to"], w["delay"]) for w in graph["wires"]) == [
        ("a.value", "b.x", 0), ("a.value", "b.y", 0), ("acc.result", "acc.s", 1), ("b.result", "acc.v", 0)]
    a = graph["nodes"][0]
    assert a["inputs"] == [{"name": "value", "type": "any", "wired": False, "value": 2.0, "unit": None,
                            "slider": {"min": 0.0, "max": 4.0, "step": 0.04}, "toggle": False}]
    assert a["params"] == [] and a["outputs"] == [{"name": "value", "type": "any", "unit": None}]
    b = graph["nodes"][1]
    assert {i["name"]: i["wired"] for i in b["inputs"]} == {"x": True, "y": True}
    assert graph["outputs"] == {"result": "b.result", "total": "acc.result"}
    assert graph["version"] == 1 and graph["groups"] == [] and graph["panels"] == []
    assert [n["pos"] for n in graph["nodes"]] == [[0, 0], [260, 0], [520, 0]]
    r = await client.get(f"/api/graph?token={TOKEN}")
    assert await r.json() == graph
    tick = await receive(ws, lambda m: m["type"] == "tick")
    assert value_of(tick, "b.result") == {"text": "5.0", "number": 5.0, "shape": None}
    await ws.close()


async def test_set_changes_values_in_later_ticks_and_a_bad_set_is_an_error(studio, tmp_path):
    path = copy_graph(tmp_path, "hello.yaml")
    before = path.read_text()
    client, _ = await studio(path)
    ws = await connect(client)
    await opening(ws)
    await ws.send_json({"op": "set", "target": "a.value", "value": 3})
    tick = await receive(ws, lambda m: m["type"] == "tick" and value_of(m, "b.result") is not None
                         and value_of(m, "b.result")["number"] == 10.0)
    assert value_of(tick, "a.value")["number"] == 3.0
    await ws.send_json({"op": "set", "target": "b.x", "value": 1})
    err = await receive(ws, lambda m: m["type"] == "error")
    assert err["op"] == "set" and err["node"] == "b" and "wired" in err["message"]
    await ws.send_json({"op": "set", "target": "nope.value", "value": 1})
    err = await receive(ws, lambda m: m["type"] == "error")
    assert err["message"] == "nope: no such node in the graph"
    assert path.read_text() == before              # set never writes
    await ws.close()


async def test_save_changes_exactly_that_scalar_and_applies_it(studio, tmp_path):
    path = copy_graph(tmp_path, "hello.yaml")
    before = path.read_text()
    client, session = await studio(path)
    ws = await connect(client)
    await opening(ws)
    await ws.send_json({"op": "save", "target": "a.value", "value": 0.5})
    graph = await receive(ws, lambda m: m["type"] == "graph")
    saved = await receive(ws, lambda m: m["type"] == "saved")
    assert saved["version"] == graph["version"] == 2
    after = path.read_text()
    assert changed_lines(before, after) == [
        ("  a:     {type: core.value, params: {value: 2.0}}", "  a:     {type: core.value, params: {value: 0.5}}")]
    tick = await receive(ws, lambda m: m["type"] == "tick" and value_of(m, "b.result") is not None
                         and value_of(m, "b.result")["number"] == 1.25)
    assert tick["version"] == 2
    await ws.close()


async def test_a_typo_in_an_expression_is_refused_with_the_validate_message(studio, tmp_path, capsys):
    path = copy_graph(tmp_path, "hello.yaml")
    before = path.read_text()
    client, session = await studio(path)
    ws = await connect(client)
    await opening(ws)
    edit = {"kind": "set_param", "id": "b", "name": "expr", "value": "x * yy + 1"}
    await ws.send_json({"op": "edit", "edit": edit})
    err = await receive(ws, lambda m: m["type"] == "error")
    assert path.read_text() == before and session.version == 1
    assert err["op"] == "edit" and err["node"] == "b"
    # the same text through `flowgraph validate` prints the same lines
    path.write_text(rt.set_param(before, "b", "expr", "x * yy + 1"))
    capsys.readouterr()
    assert main(["validate", str(path)]) == 1
    assert err["message"] == capsys.readouterr().err.rstrip("\n")
    assert re.match(rf"{re.escape(str(path))}:10:\d+: node 'b' ", err["message"])
    await ws.close()


async def test_edits_write_the_file_and_undo_redo_restore_it_byte_for_byte(studio, tmp_path):
    path = copy_graph(tmp_path, "hello.yaml")
    original = path.read_text()
    client, session = await studio(path)
    ws = await connect(client)
    await opening(ws)
    edits = [{"kind": "add_node", "id": "c", "type": "core.expression", "params": {"expr": "x * 2"}, "pos": [780, 0]},
             {"kind": "connect", "from": "acc.result", "to": "c.x"},
             {"kind": "move", "id": "a", "pos": [10, 20.4]},
             {"kind": "preview", "id": "a", "on": True},
             {"kind": "pin", "port": "c.result", "pos": [900, 40]}]
    texts = [original]
    for edit in edits:
        await ws.send_json({"op": "edit", "edit": edit})
        graph = await receive(ws, lambda m: m["type"] in ("graph", "error"))
        assert graph["type"] == "graph", graph
        texts.append(path.read_text())
    assert graph["panels"] == [{"port": "c.result", "pos": [900, 40]}]
    assert next(n for n in graph["nodes"] if n["id"] == "a")["pos"] == [10, 20.4]
    assert ("acc.result", "c.x") in {(w["from"], w["to"]) for w in graph["wires"]}
    assert "# The smallest useful graph" in texts[-1]
    for expected in reversed(texts[:-1]):
        await ws.send_json({"op": "undo"})
        await receive(ws, lambda m: m["type"] == "graph")
        assert path.read_text() == expected
    await ws.send_json({"op": "undo"})
    err = await receive(ws, lambda m: m["type"] == "error")
    assert err["message"] == "nothing to undo"
    for expected in texts[1:]:
        await ws.send_json({"op": "redo"})
        await receive(ws, lambda m: m["type"] == "graph")
        assert path.read_text() == expected
    await ws.send_json({"op": "edit", "edit": {"kind": "remove_node", "id": "c"}})
    graph = await receive(ws, lambda m: m["type"] in ("graph", "error"))
    assert graph["type"] == "graph" and [n["id"] for n in graph["nodes"]] == ["a", "b", "acc"]
    assert graph["panels"] == [] and "port: c.result" not in path.read_text() and "  c:" not in path.read_text()
    await ws.close()


async def test_an_external_edit_reloads_and_the_own_writes_do_not(studio, tmp_path):
    path = copy_graph(tmp_path, "hello.yaml")
    client, session = await studio(path)
    ws = await connect(client)
    await opening(ws)
    await ws.send_json({"op": "save", "target": "a.value", "value": 1.0})
    await receive(ws, lambda m: m["type"] == "graph" and m["version"] == 2)
    await asyncio.sleep(0.6)                           # several mtime polls: no second reload
    assert session.version == 2
    text = path.read_text().replace("{value: 1.0}", "{value: 4.0}")
    os.utime(path, ns=(time.time_ns(), time.time_ns()))
    path.write_text(text)
    graph = await receive(ws, lambda m: m["type"] == "graph")
    assert graph["version"] == 3 and graph["nodes"][0]["inputs"][0]["value"] == 4.0
    await receive(ws, lambda m: m["type"] == "tick" and value_of(m, "b.result") is not None
                  and value_of(m, "b.result")["number"] == 17.0)
    await ws.close()


async def test_an_invalid_external_edit_keeps_the_old_graph_and_sends_the_error(studio, tmp_path):
    path = copy_graph(tmp_path, "hello.yaml")
    client, session = await studio(path)
    ws = await connect(client)
    await opening(ws)
    bad = path.read_text().replace("in: {x: a.value, y: a.value}", "in: {x: a.value, y: aa.value}")
    path.write_text(bad)
    err = await receive(ws, lambda m: m["type"] == "error")
    assert err["op"] == "reload" and err["node"] == "b"
    assert err["message"] == (f"{path}:10:83: node 'b' input 'y': wire from unknown node 'aa'; "
                              f"did you mean 'a'? [nodes.b.in.y]")
    assert session.version == 1
    await ws.send_json({"op": "set", "target": "a.value", "value": 3})   # the old graph still runs
    await receive(ws, lambda m: m["type"] == "tick" and value_of(m, "b.result") is not None
                  and value_of(m, "b.result")["number"] == 10.0)
    await asyncio.sleep(0.5)
    assert session.version == 1                        # reported once, not reloaded again
    await ws.close()


async def test_unknown_ops_and_edits_are_errors(studio, tmp_path):
    client, _ = await studio(copy_graph(tmp_path, "hello.yaml"))
    ws = await connect(client)
    await opening(ws)
    await ws.send_json({"op": "fly"})
    assert "unknown op 'fly'" in (await receive(ws, lambda m: m["type"] == "error"))["message"]
    await ws.send_json({"op": "edit", "edit": {"kind": "teleport", "id": "a"}})
    assert "unknown edit kind 'teleport'" in (await receive(ws, lambda m: m["type"] == "error"))["message"]
    await ws.send_json({"op": "edit", "edit": {"kind": "disconnect", "to": "a.value"}})
    err = await receive(ws, lambda m: m["type"] == "error")
    assert err["message"] == "node 'a': input 'value' is not wired"
    await ws.send_str("{not json")
    assert (await receive(ws, lambda m: m["type"] == "error"))["message"].startswith("not JSON")
    await ws.close()


# --------------------------------------------------------------------------- #
# Ticks: merged, rate-limited, only what changed
# --------------------------------------------------------------------------- #

def chain_graph(path: Path, n: int) -> Path:
    """A timer's tick count through a chain of ``n`` expressions, beside ``n // 10`` constants."""
    lines = ["flowgraph: 1", "name: chain", "nodes:", "  clock: {type: core.timer}",
             "  n0: {type: core.expression, params: {expr: \"t + 0\"}, in: {t: clock.ticks}}"]
    lines += [f"  n{i}: {{type: core.expression, params: {{expr: \"x + 1\"}}, in: {{x: n{i - 1}.result}}}}"
              for i in range(1, n)]
    lines += [f"  c{i}: {{type: core.value, params: {{value: {i}.5}}}}" for i in range(n // 10)]
    lines += ["run: {rate: 200}"]
    path.write_text("\n".join(lines) + "\n")
    return path


async def test_a_500_node_graph_gets_at_most_one_message_per_tick_with_only_what_changed(studio, tmp_path):
    path = chain_graph(tmp_path / "chain.yaml", 500)
    client, session = await studio(path, max_rate=1000)
    ws = await connect(client)
    early: list[dict[str, Any]] = []
    _, graph = await opening(ws, early)
    assert len(graph["nodes"]) == 551
    ticks_early = [m for m in early if m["type"] == "tick"]
    first = ticks_early[0] if ticks_early else await receive(ws, lambda m: m["type"] == "tick")
    assert "c0.value" in first["values"] and len(first["values"]) >= 550    # the first is complete
    ticks = ticks_early or [first]
    start = session.ticks
    while len(ticks) < 60:
        ticks.append(await receive(ws, lambda m: m["type"] == "tick"))
    numbers = [t["tick"] for t in ticks]
    assert numbers == sorted(set(numbers))                 # one message per tick at most, in order
    assert session.ticks > start and numbers[-1] < session.ticks   # and none for a tick not yet run
    for t in ticks[1:]:
        assert not any(k.startswith("c") and not k.startswith("clock") for k in t["values"]), "constants resent"
        if t["tick"] == ticks[ticks.index(t) - 1]["tick"] + 1:     # consecutive ticks: the chain moved by one
            assert set(t["values"]) == {f"n{i}.result" for i in range(500)} | {"clock.ticks", "clock.elapsed"}
        assert t["status"] == {}
    last = ticks[-1]
    assert value_of(last, "n499.result")["number"] == value_of(last, "n0.result")["number"] + 499
    await ws.close()


async def test_ticks_are_merged_down_to_max_rate_per_client(studio, tmp_path):
    path = chain_graph(tmp_path / "chain.yaml", 20)
    client, session = await studio(path, max_rate=10)
    ws = await connect(client)
    await opening(ws)
    await receive(ws, lambda m: m["type"] == "tick")
    start, t0 = session.ticks, time.monotonic()
    messages = []
    while time.monotonic() - t0 < 1.0:
        messages.append(await receive(ws, lambda m: m["type"] == "tick"))
    elapsed = time.monotonic() - t0
    ticks = session.ticks - start
    assert ticks > 3 * len(messages)                     # 200 Hz of ticks, about 10 messages a second
    assert len(messages) <= 10 * elapsed + 2
    last = messages[-1]
    assert value_of(last, "n19.result")["number"] == value_of(last, "n0.result")["number"] + 19   # merged: newest wins
    await ws.close()


# --------------------------------------------------------------------------- #
# Emergency stop and live info
# --------------------------------------------------------------------------- #

STOPPER = '''
from flowgraph import Input, Node, Output

STOPS = []


class Stopper(Node):
    """Counts emergency stops."""
    type_name = "test.stopper"
    x = Input(0.0, type=float)
    y = Output(float)

    def compute(self, x):
        return x

    def emergency_stop(self):
        STOPS.append(self.id)

    def studio_info(self):
        return {"state": "fine", "stops": len(STOPS)}


class Broken(Node):
    """Its stop cannot be sent."""
    type_name = "test.broken"
    y = Output(float)

    def compute(self):
        return 1.0

    def emergency_stop(self):
        raise RuntimeError("port closed")
'''


async def test_estop_calls_emergency_stop_on_every_node_that_has_it(studio, tmp_path):
    plugin = tmp_path / "stopper.py"
    plugin.write_text(STOPPER)
    path = tmp_path / "g.yaml"
    path.write_text(textwrap.dedent("""\
        flowgraph: 1
        nodes:
          a: {type: core.value, params: {value: 1.0}}
          m1: {type: test.stopper, in: {x: a.value}}
          m2: {type: test.stopper}
          bad: {type: test.broken}
        """))
    client, session = await studio(path, nodes=[str(plugin)])
    ws = await connect(client)
    await opening(ws)
    tick = await receive(ws, lambda m: m["type"] == "tick" and m["live"])
    assert tick["live"] == {"m1": {"state": "fine", "stops": 0}, "m2": {"state": "fine", "stops": 0}}
    await ws.send_json({"op": "estop"})
    reply = await receive(ws, lambda m: m["type"] == "estop")
    assert reply["stopped"] == ["m1", "m2"]
    assert reply["failed"] == {"bad": "RuntimeError: port closed"}
    tick = await receive(ws, lambda m: m["type"] == "tick" and m["live"])
    assert tick["live"]["m1"] == {"state": "fine", "stops": 2}
    await ws.close()


async def test_previews_are_sent_for_nodes_with_preview_on(studio, tmp_path):
    path = tmp_path / "g.yaml"
    path.write_text(textwrap.dedent("""\
        flowgraph: 1
        nodes:
          p: {type: core.value, params: {value: [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]}}
          q: {type: core.value, params: {value: [[1.0, 0.0, 0.0]]}}
        ui:
          nodes:
            p: {preview: true}
        """))
    client, session = await studio(path)
    ws = await connect(client)
    _, graph = await opening(ws)
    assert [n["preview"] for n in graph["nodes"]] == [True, False]
    tick = await receive(ws, lambda m: m["type"] == "tick" and m["previews"])
    assert list(tick["previews"]) == ["p"]
    assert tick["previews"]["p"]["points"] == [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    await ws.send_json({"op": "edit", "edit": {"kind": "preview", "id": "q", "on": True}})
    graph = await receive(ws, lambda m: m["type"] == "graph")
    tick = await receive(ws, lambda m: m["type"] == "tick" and m["previews"])
    assert set(tick["previews"]) == {"p", "q"}
    await ws.close()


# --------------------------------------------------------------------------- #
# live_track.yaml on the mock board (slow: the robot, its IK table, the board)
# --------------------------------------------------------------------------- #

@pytest.mark.slow
async def test_live_track_on_the_mock_board(studio, tmp_path):
    path = copy_graph(tmp_path, "live_track.yaml")
    original = path.read_text()
    client, session = await studio(path, param_all=[("--device mock", "device", "mock")])
    ws = await connect(client)
    _, graph = await opening(ws)
    spec = rt.load(original)
    assert [n["id"] for n in graph["nodes"]] == list(spec["nodes"])
    wires = set()
    for nid, entry in spec["nodes"].items():
        for port, w in (entry.get("in") or {}).items():
            wires.add((w if isinstance(w, str) else w["from"], f"{nid}.{port}"))
    assert {(w["from"], w["to"]) for w in graph["wires"]} == wires

    def steps(m):
        v = value_of(m, "winder.steps")
        return v["text"] if v else None

    tick = await receive(ws, lambda m: m["type"] == "tick" and steps(m) is not None, timeout=30)
    before = steps(tick)
    assert tick["live"]["out"]["state"] == "connected" and "distance" in tick["live"]["sense"]
    await ws.send_json({"op": "set", "target": "pretension.value", "value": 0.02})
    await receive(ws, lambda m: m["type"] == "tick" and steps(m) not in (None, before), timeout=30)

    await ws.send_json({"op": "save", "target": "pretension.value", "value": 0.015})
    await receive(ws, lambda m: m["type"] == "graph", timeout=30)
    assert changed_lines(original, path.read_text()) == [("    params: {value: 0.01}", "    params: {value: 0.015}")]
    assert path.read_text().count("#") == original.count("#")

    await ws.send_json({"op": "estop"})
    reply = await receive(ws, lambda m: m["type"] == "estop")
    assert reply["stopped"] == ["out"] and reply["failed"] == {}
    tick = await receive(ws, lambda m: m["type"] == "tick" and m["live"].get("out", {}).get("held"), timeout=10)
    await ws.close()


# --------------------------------------------------------------------------- #
# The command line
# --------------------------------------------------------------------------- #

def test_studio_without_the_npm_packages_exits_2_with_the_message(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("FLOWGRAPH_STUDIO_VENDOR", str(tmp_path / "node_modules"))
    assert main(["studio", str(GRAPHS / "hello.yaml"), "--no-browser"]) == 2
    assert capsys.readouterr().err == f"the studio's page needs its npm packages: run `npm ci` in {tmp_path}\n"


def test_studio_refuses_an_invalid_file_like_run(tmp_path, vendor, monkeypatch, capsys):
    monkeypatch.setenv("FLOWGRAPH_STUDIO_VENDOR", str(vendor))
    bad = tmp_path / "bad.yaml"
    bad.write_text("flowgraph: 1\nnodes:\n  a: {type: core.valu}\n")
    assert main(["studio", str(bad), "--no-browser"]) == 2
    assert "unknown node type 'core.valu'" in capsys.readouterr().err


@pytest.mark.slow
def test_studio_prints_its_url_serves_and_stops_on_sigterm(tmp_path, vendor):
    path = copy_graph(tmp_path, "hello.yaml")
    env = {**os.environ, "FLOWGRAPH_STUDIO_VENDOR": str(vendor)}
    proc = subprocess.Popen([sys.executable, "-m", "flowgraph.cli", "studio", str(path), "--no-browser"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()
        m = re.fullmatch(r"flowgraph studio: http://127\.0\.0\.1:(\d+)/\?token=([A-Za-z0-9_\-]{32})\n", line)
        assert m, line
        import urllib.request
        with urllib.request.urlopen(f"http://127.0.0.1:{m.group(1)}/api/graph?token={m.group(2)}") as r:
            assert json.loads(r.read())["name"] == "hello"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
