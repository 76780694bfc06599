"""The studio's live image panels, server side: ``GET /image`` and the ``images`` of a summary.

An output whose value is an image path (or a list of them: the plot nodes' ``files``) gets
``"images": [{"index", "name", "mtime_ns"}]`` in its summary, re-stated each tick so that a file
rewritten in place reaches the page; ``/image?node=&port=&index=`` serves only the file that
output's current value names (pytest-aiohttp, no browser; small core.value graphs, fast).
"""
from __future__ import annotations

import json
import os
import struct
import time
import zlib
from pathlib import Path
from typing import Any, Callable

import pytest

from flowgraph.studio.server import COOKIE, TOKEN_REFUSED, make_app
from flowgraph.studio.session import Session
from flowgraph.studio.values import image_entries, image_paths

TOKEN = "image-test-token-0123456789"


def png(width: int = 2, height: int = 2, rgb: tuple[int, int, int] = (200, 30, 30)) -> bytes:
    """A small valid PNG of one colour."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    rows = b"".join(b"\x00" + bytes(rgb) * width for _ in range(height))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))


SVG = b'<?xml version="1.0"?>\n<svg xmlns="http://www.w3.org/2000/svg" width="4" height="4"></svg>\n'


@pytest.fixture
def files(tmp_path):
    """The files the graph's values name (and one that no value names)."""
    f = {"png": tmp_path / "a.png", "svg": tmp_path / "b.svg", "txt": tmp_path / "notes.txt",
         "fake": tmp_path / "fake.png", "missing": tmp_path / "later.png", "other": tmp_path / "other.png",
         "rel": tmp_path / "pics" / "c.png", "link": tmp_path / "link.png"}
    f["png"].write_bytes(png())
    f["svg"].write_bytes(SVG)
    f["txt"].write_text("not an image\n")
    f["fake"].write_text("not a PNG either\n")
    f["other"].write_bytes(png(rgb=(0, 0, 255)))      # an image no output names
    f["rel"].parent.mkdir()
    f["rel"].write_bytes(png(rgb=(0, 255, 0)))
    f["link"].symlink_to(f["txt"])
    return f


@pytest.fixture
def graph_file(tmp_path, files):
    lst = [str(files[k]) for k in ("png", "txt", "fake", "missing", "svg", "link")]
    text = (
        "flowgraph: 1\n"
        "name: images\n"
        "nodes:\n"
        f"  pic: {{type: core.value, params: {{value: {json.dumps(str(files['png']))}}}}}\n"
        f"  many: {{type: core.value, params: {{value: {json.dumps(lst)}}}}}\n"
        f"  text: {{type: core.value, params: {{value: {json.dumps(str(files['txt']))}}}}}\n"
        "  rel: {type: core.value, params: {value: pics/c.png}}\n"
        "  num: {type: core.value, params: {value: 2.5}}\n"
        "run: {rate: 50}\n")
    path = tmp_path / "images.yaml"
    path.write_text(text)
    return path


@pytest.fixture
async def studio(aiohttp_client, tmp_path, graph_file):
    static = tmp_path / "static"
    static.mkdir()
    (static / "index.html").write_text("<!doctype html><title>studio</title>\n")
    session = Session(graph_file)
    session.load()
    session.start()
    app = make_app(session, token=TOKEN, vendor=tmp_path / "node_modules", static=static)
    client = await aiohttp_client(app)
    yield client
    session.stop()


async def get_image(client, node: str, port: str = "value", index: int | str | None = None, **extra):
    query = f"/image?node={node}&port={port}&token={TOKEN}" + ("" if index is None else f"&index={index}")
    query += "".join(f"&{k}={v}" for k, v in extra.items())
    return await client.get(query)


async def receive(ws, want: Callable[[dict[str, Any]], bool], timeout: float = 3.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            raise AssertionError(f"no matching message within {timeout} s")
        msg = await ws.receive(timeout=left)
        data = json.loads(msg.data)
        if want(data):
            return data


def images_of(msg: dict[str, Any], key: str) -> Any:
    return ((msg.get("values") or {}).get(key) or {}).get("images")


# --------------------------------------------------------------------------- #
# values.py
# --------------------------------------------------------------------------- #

def test_image_paths_are_strs_or_lists_of_strs_with_an_image_suffix(tmp_path):
    assert image_paths("/x/a.PNG") == {0: "/x/a.PNG"}
    assert image_paths(["/x/a.png", "/x/a.csv", "/x/a.svg", "/x/a.webp"]) == {0: "/x/a.png", 2: "/x/a.svg", 3: "/x/a.webp"}
    assert image_paths("a.jpg", "/base") == {0: "/base/a.jpg"}
    assert image_paths("a.jpg") == {0: "a.jpg"}
    for value in ("/x/a.txt", "", 3, None, ["/x/a.png", 3], [], {"a": "/x/a.png"}, b"/x/a.png"):
        assert image_paths(value) is None, value
    (tmp_path / "a.png").write_bytes(b"x")
    (tmp_path / "dir.png").mkdir()
    entries = image_entries({0: str(tmp_path / "a.png"), 1: str(tmp_path / "no.png"), 2: str(tmp_path / "dir.png")})
    assert entries[0] == {"index": 0, "name": "a.png", "mtime_ns": os.stat(tmp_path / "a.png").st_mtime_ns}
    assert [e["mtime_ns"] for e in entries[1:]] == [None, None]


# --------------------------------------------------------------------------- #
# GET /image
# --------------------------------------------------------------------------- #

async def test_the_route_serves_the_image_an_output_names(studio, files):
    r = await get_image(studio, "pic")
    assert r.status == 200
    assert r.headers["Content-Type"] == "image/png"
    assert r.headers["Cache-Control"] == "no-store"
    assert await r.read() == files["png"].read_bytes()
    r = await get_image(studio, "many", index=4)
    assert r.status == 200 and r.headers["Content-Type"] == "image/svg+xml"
    assert "sandbox" in r.headers["Content-Security-Policy"]     # an SVG opened alone runs no script
    assert await r.read() == SVG
    r = await get_image(studio, "many", index=0)
    assert r.status == 200 and await r.read() == files["png"].read_bytes()
    r = await get_image(studio, "rel")                           # relative to the graph file's folder
    assert r.status == 200 and await r.read() == files["rel"].read_bytes()


async def test_the_route_is_behind_the_token_host_and_origin_checks(studio):
    for query in ("", "&token=wrong"):
        r = await studio.get(f"/image?node=pic&port=value{query}")
        assert r.status == 403
        assert await r.text() == TOKEN_REFUSED
    r = await studio.get("/image?node=pic&port=value", cookies={COOKIE: "wrong"})
    assert r.status == 403
    r = await studio.get("/image?node=pic&port=value", cookies={COOKIE: TOKEN})
    assert r.status == 200
    port = studio.server.port
    r = await studio.get(f"/image?node=pic&port=value&token={TOKEN}", headers={"Origin": "http://evil.example"})
    assert r.status == 403
    r = await studio.get(f"/image?node=pic&port=value&token={TOKEN}", headers={"Host": f"evil.example:{port}"})
    assert r.status == 403


async def test_the_route_refuses_what_is_not_an_image_the_outputs_name(studio, files):
    refused = [
        ("many", "value", 1),        # notes.txt: not an image suffix
        ("many", "value", 2),        # fake.png: text, not PNG data
        ("many", "value", 3),        # later.png: not written yet
        ("many", "value", 5),        # link.png -> notes.txt
        ("many", "value", 6),        # past the list's end
        ("many", "value", "x"),
        ("text", "value", None),     # a str value that is not an image path
        ("num", "value", None),      # not a path at all
        ("pic", "value", 1),
        ("nope", "value", None),     # no such node
        ("pic", "nope", None),       # no such output
        ("", "", None),
    ]
    for node, port, index in refused:
        r = await get_image(studio, node, port, index)
        assert r.status == 404, (node, port, index)
        body = await r.text()
        assert body.startswith("flowgraph studio: ") and "\n" not in body.strip(), body
    # a path in the query is no way in: only the value's own file is read
    r = await get_image(studio, "pic", path=str(files["other"]), file=str(files["other"]))
    assert r.status == 200 and await r.read() == files["png"].read_bytes()
    r = await studio.get(f"/image?path={files['other']}&token={TOKEN}")
    assert r.status == 404


# --------------------------------------------------------------------------- #
# Summaries: images and their mtimes, a rewrite in place reaches the page
# --------------------------------------------------------------------------- #

async def test_a_rewrite_of_the_file_changes_the_summary_in_the_next_tick(studio, files):
    ws = await studio.ws_connect(f"/ws?token={TOKEN}")
    first = await receive(ws, lambda m: m["type"] == "tick" and images_of(m, "pic.value"))
    m0 = os.stat(files["png"]).st_mtime_ns
    assert images_of(first, "pic.value") == [{"index": 0, "name": "a.png", "mtime_ns": m0}]
    many = images_of(first, "many.value")
    assert [(e["index"], e["name"]) for e in many] == [(0, "a.png"), (2, "fake.png"), (3, "later.png"),
                                                       (4, "b.svg"), (5, "link.png")]
    assert many[2]["mtime_ns"] is None                              # later.png: not there yet
    assert images_of(first, "text.value") is None and images_of(first, "num.value") is None
    assert first["values"]["pic.value"]["text"].endswith("a.png")   # the usual summary is kept

    new = png(rgb=(10, 200, 10))
    files["png"].write_bytes(new)                                   # the same path, new content
    m1 = m0 + 7_000_000_000
    os.utime(files["png"], ns=(m1, m1))
    files["missing"].write_bytes(png())
    tick = await receive(ws, lambda m: m["type"] == "tick" and images_of(m, "pic.value"))
    assert images_of(tick, "pic.value") == [{"index": 0, "name": "a.png", "mtime_ns": m1}]
    # the list's entries (the same two files) change too: in that tick or, for the second file, the next
    seen = {"many.value": None}
    while True:
        seen.update(tick.get("values") or {})
        many = (seen["many.value"] or {}).get("images") or []
        if len(many) == 5 and many[0]["mtime_ns"] == m1 and many[2]["mtime_ns"] is not None:
            break
        tick = await receive(ws, lambda m: m["type"] == "tick")
    assert many[2]["mtime_ns"] == os.stat(files["missing"]).st_mtime_ns
    r = await get_image(studio, "pic")
    assert await r.read() == new
    r = await get_image(studio, "many", index=3)
    assert r.status == 200
    # nothing changes any more: the next ticks carry no image summaries
    last = tick["tick"]
    for _ in range(4):
        quiet = await receive(ws, lambda m: m["type"] == "tick" and m["tick"] > last)
        last = quiet["tick"]
        assert not quiet.get("values"), quiet["values"]
    await ws.close()
