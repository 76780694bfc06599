"""flowgraph studio end to end: the real command line, the real page, Debian's Chromium (Playwright, sync API).

Each studio is ``python -m flowgraph.cli studio FILE [--device mock] --no-browser --port 0`` in a
subprocess whose working folder holds a copy of the graph (edits never touch ``graphs/``); its URL
line is read from stdout (drained by a thread from then on: ``core.print`` writes there), and it
must exit 0 on SIGTERM.  One browser per module, a fresh page (its own context: no cookie) per
test; every test fails if its page logged an error (console or uncaught; SwiftShader's "GPU stall
due to ReadPixels" warnings aside).  The canvas is a <canvas>: state is read from
``window.studio`` and gestures go through ``page.mouse`` at the coordinates it gives.

One live_track studio on the mock board serves the tests that do not change its file (the
structure, the token checks, the screenshot) and, last, the slider drag (which saves); the tests
that edit a file, and the 500-node graph, have studios of their own.

Set ``FLOWGRAPH_STUDIO_SCREENSHOT=PATH`` to also write the README's screenshot there.
"""
from __future__ import annotations

import asyncio
import concurrent.futures
import difflib
import json
import os
import queue
import re
import shutil
import signal
import struct
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
GRAPHS = ROOT / "graphs"
CHROMIUM = Path("/usr/bin/chromium")
THREE = ROOT / "node_modules" / "three" / "build" / "three.module.js"
# never --disable-gpu / --disable-software-rasterizer: WebGL runs through SwiftShader
CHROMIUM_ARGS = ["--no-sandbox", "--disable-background-networking", "--disable-component-update", "--no-first-run"]
VIEWPORT = {"width": 1600, "height": 1000}
SCREENSHOT_ENV = "FLOWGRAPH_STUDIO_SCREENSHOT"

pytestmark = [pytest.mark.browser, pytest.mark.slow]

_missing = [f"{p} ({how})" for p, how in ((CHROMIUM, "apt-get install chromium"), (THREE, "npm ci"))
            if not p.is_file()]
if _missing:
    _why = "the studio's browser tests need " + " and ".join(_missing)
    if os.environ.get("CI"):          # CI installs both: a missing one there is a broken set-up, not a skip
        pytest.fail(_why + " (CI is set: CI installs them)", pytrace=False)
    pytest.skip(_why, allow_module_level=True)

from playwright.sync_api import Browser, Page, sync_playwright  # noqa: E402  (after the skip)

from flowgraph.studio.server import ORIGIN_REFUSED, TOKEN_REFUSED, HOST_REFUSED  # noqa: E402

STARTUP_S = 60.0        # the studio's URL line (live_track: the robot, the IK table, the board's handshake)
READY_MS = 60_000       # goto -> window.studio.ready
WAIT_MS = 30_000        # any other state the page should reach
FEW_TICKS = 5           # "within a few ticks"
SET_TICKS = 50          # a `set` leaving the page -> applied on the tick thread (1 s at live_track's 50 Hz)
URL_LINE = re.compile(r"flowgraph studio: (http://127\.0\.0\.1:(\d+)/\?token=([A-Za-z0-9_\-]{32}))")
IGNORED_CONSOLE = re.compile(r"GPU stall due to ReadPixels")


# --------------------------------------------------------------------------- #
# The studio process
# --------------------------------------------------------------------------- #

class StudioProcess:
    """``flowgraph studio`` on ``graph`` (run in the graph's folder), up once its URL line is read."""

    def __init__(self, graph: Path, *args: str):
        self.graph = graph
        self.stderr_path = graph.parent / f"{graph.stem}.studio-stderr.txt"
        self._stderr = open(self.stderr_path, "w", encoding="utf-8")
        self.stdout: list[str] = []
        self._lines: queue.Queue[str] = queue.Queue()
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        env.pop("FLOWGRAPH_STUDIO_VENDOR", None)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "flowgraph.cli", "studio", graph.name, *args, "--no-browser", "--port", "0"],
            cwd=graph.parent, stdout=subprocess.PIPE, stderr=self._stderr, stdin=subprocess.DEVNULL,
            text=True, bufsize=1, env=env)
        threading.Thread(target=self._drain, name=f"studio-stdout-{graph.stem}", daemon=True).start()
        try:
            self.url, self.port, self.token = self._url_line()
        except BaseException:
            self.proc.kill()
            self.proc.wait(10)
            self._stderr.close()
            raise
        self.base = f"http://127.0.0.1:{self.port}"

    def _drain(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:          # read to the end, or core.print would fill the pipe
            self.stdout.append(line)
            self._lines.put(line)

    def _url_line(self) -> tuple[str, int, str]:
        deadline = time.monotonic() + STARTUP_S
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no URL line from the studio within {STARTUP_S:.0f} s\n{self.stderr_tail()}")
            try:
                line = self._lines.get(timeout=min(left, 0.25))
            except queue.Empty:
                if self.proc.poll() is not None:
                    raise AssertionError(f"the studio exited with {self.proc.returncode} before printing its URL\n"
                                         f"{self.stderr_tail()}") from None
                continue
            m = URL_LINE.fullmatch(line.rstrip("\n"))
            if m:
                return m.group(1), int(m.group(2)), m.group(3)

    def stderr_tail(self, n: int = 40) -> str:
        if not self._stderr.closed:
            self._stderr.flush()
        lines = self.stderr_path.read_text(encoding="utf-8", errors="replace").splitlines()
        return "studio stderr (last lines):\n" + "\n".join(lines[-n:])

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> None:
        """SIGTERM; the studio must exit 0 (within 30 s) having logged no traceback."""
        try:
            if self.proc.poll() is None:
                self.proc.send_signal(signal.SIGTERM)
            try:
                code = self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
                raise AssertionError(f"the studio did not stop within 30 s of SIGTERM\n{self.stderr_tail()}") from None
        finally:
            self._stderr.close()
        err = self.stderr_path.read_text(encoding="utf-8", errors="replace")
        assert code == 0, f"the studio exited with {code} on SIGTERM\n{self.stderr_tail()}"
        assert "Traceback" not in err, f"the studio logged a traceback\n{self.stderr_tail(80)}"


def copy_graph(folder: Path, name: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    dest = folder / name
    shutil.copy(GRAPHS / name, dest)
    return dest


# --------------------------------------------------------------------------- #
# The browser and its pages
# --------------------------------------------------------------------------- #

class ConsoleLog:
    """A page's console errors and uncaught errors; ``expect(pattern)`` lets a test's own through."""

    def __init__(self) -> None:
        self.errors: list[str] = []
        self.expected: list[re.Pattern[str]] = []

    def on_console(self, msg: Any) -> None:
        if msg.type == "error" and not IGNORED_CONSOLE.search(msg.text):
            self.errors.append(f"console.error: {msg.text}")

    def on_page_error(self, exc: Any) -> None:
        self.errors.append(f"uncaught: {exc}")

    def expect(self, pattern: str) -> None:
        self.expected.append(re.compile(pattern))

    def unexpected(self) -> list[str]:
        return [e for e in self.errors if not any(p.search(e) for p in self.expected)]


@pytest.fixture(scope="module")
def browser() -> Browser:
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def console() -> ConsoleLog:
    return ConsoleLog()


@pytest.fixture
def page(browser: Browser, console: ConsoleLog) -> Page:
    """A fresh page in a context of its own; the test fails if the page logged an error.

    Tests ask for their studio before the page, so that the page is closed before the studio stops.
    """
    p = browser.new_page(viewport=VIEWPORT)
    p.set_default_timeout(WAIT_MS)
    p.on("console", console.on_console)
    p.on("pageerror", console.on_page_error)
    try:
        yield p
    finally:
        p.close()
    bad = console.unexpected()
    assert not bad, "the page logged errors:\n" + "\n".join(bad)


def open_studio(page: Page, studio: StudioProcess) -> float:
    """Go to the studio's URL and wait for window.studio.ready; the seconds it took."""
    t0 = time.perf_counter()
    response = page.goto(studio.url)
    assert response is not None and response.status == 200
    page.wait_for_function("() => window.studio?.timings?.firstDrawnAt != null", timeout=READY_MS)
    assert page.evaluate("window.studio.ready") is True
    return time.perf_counter() - t0


def wait_ticks(page: Page, n: int, timeout: float = WAIT_MS) -> None:
    """Until the page has received ``n`` more tick messages."""
    start = page.evaluate("studio.tickCount")
    page.wait_for_function("([start, n]) => studio.tickCount >= start + n", arg=[start, n], timeout=timeout)


def on_canvas(page: Page, xy: list[float] | None) -> tuple[float, float]:
    """``xy`` (page coordinates) if the graph canvas is what a click there would hit."""
    assert xy, "no such node, widget or value on the canvas"
    assert page.evaluate("([x, y]) => document.elementFromPoint(x, y) === document.getElementById('graph-canvas')",
                         xy), f"{xy} is not on the graph canvas (covered or off screen)"
    return xy[0], xy[1]


#: the litegraph graph as the page built it: flowgraph nodes and links by port name
CANVAS_JS = """() => {
  const g = studio.graph;
  const nodes = g._nodes.filter((n) => n.fg && !n.fg.isPanel).map((n) => [String(n.id), n.fg.type]);
  const links = [...g.links.values()].map((l) => {
    const s = g.getNodeById(l.origin_id), t = g.getNodeById(l.target_id);
    return [`${s.id}.${s.outputs[l.origin_slot].name}`, `${t.id}.${t.inputs[l.target_slot].name}`, l.fgDelay ?? 0];
  });
  return { nodes, links, total: g._nodes.length };
}"""

#: the ik preview's points as the viewport holds them (three.js Points), flattened
SCENE_POINTS_JS = """() => {
  const out = [];
  studio.viewport.scene.traverse((o) => { if (o.isPoints) out.push(...o.geometry.attributes.position.array); });
  return out;
}"""

#: every op the page sends, with the newest tick it had then (an init script: before the page's own)
SEND_HOOK_JS = """
window.__sent = [];
const __send = WebSocket.prototype.send;
WebSocket.prototype.send = function (data) {
  window.__sent.push({ msg: JSON.parse(String(data)), tick: window.studio?.lastTick?.tick ?? null });
  return __send.call(this, data);
};
"""

#: a websocket from the page: which of open / error / close happened (and the close code)
WS_TRY_JS = """(url) => new Promise((resolve) => {
  const events = [];
  const ws = new WebSocket(url);
  ws.onopen = () => { events.push("open"); ws.close(1000); };
  ws.onerror = () => events.push("error");
  ws.onclose = (e) => { events.push("close"); resolve({ events, code: e.code }); };
})"""


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", data[16:24])


def wires_of(spec: dict[str, Any]) -> list[tuple[str, str, int]]:
    """(from, to, delay) of every ``in:`` entry of a graph file."""
    out = []
    for nid, node in spec["nodes"].items():
        for port, w in (node.get("in") or {}).items():
            source, delay = (w["from"], w.get("delay", 0)) if isinstance(w, dict) else (w, 0)
            out.append((source, f"{nid}.{port}", delay))
    return out


# --------------------------------------------------------------------------- #
# live_track on the mock board: one studio for the tests that leave its file alone, then the slider
# --------------------------------------------------------------------------- #

@pytest.fixture(scope="class")
def live(tmp_path_factory) -> StudioProcess:
    studio = StudioProcess(copy_graph(tmp_path_factory.mktemp("live"), "live_track.yaml"), "--device", "mock")
    try:
        yield studio
    finally:
        studio.stop()


class TestLiveTrack:
    """In this order: the slider drag, which saves the file, comes last."""

    def test_canvas_shows_exactly_the_files_nodes_and_wires(self, page, live):
        spec = yaml.safe_load(live.graph.read_text(encoding="utf-8"))
        open_studio(page, live)
        got = page.evaluate(CANVAS_JS)
        assert sorted(map(tuple, got["nodes"])) == sorted((nid, n["type"]) for nid, n in spec["nodes"].items())
        assert got["total"] == len(spec["nodes"])          # no panel or stray node either
        want = wires_of(spec)
        assert ("bend.result", "bend.b", 1) in want          # the delayed wire back into its own node
        assert sorted(map(tuple, got["links"])) == sorted(want)

    def test_wrong_or_missing_token_and_foreign_origin_are_refused(self, page, console, live):
        console.expect(r"status of 403 \(Forbidden\)")
        console.expect(r"WebSocket connection to .* Unexpected response code: 403")
        wrong = live.token[:-1] + ("A" if live.token[-1] != "A" else "B")     # same length, one character off
        for url in (f"{live.base}/", f"{live.base}/?token=", f"{live.base}/?token={wrong}",
                    f"{live.base}/api/graph?token={wrong}", f"{live.base}/static/studio.js"):
            response = page.goto(url)
            assert response is not None and response.status == 403, url
            assert page.inner_text("body").strip() == TOKEN_REFUSED, url
        # from a page of the studio's own origin that holds no cookie: the token decides
        ws = f"ws://127.0.0.1:{live.port}/ws"
        for url in (ws, f"{ws}?token=", f"{ws}?token={wrong}"):
            assert page.evaluate(WS_TRY_JS, url) == {"events": ["error", "close"], "code": 1006}, url
        assert page.evaluate(WS_TRY_JS, f"{ws}?token={live.token}") == {"events": ["open", "close"], "code": 1000}
        refused = [e for e in console.errors if "WebSocket connection" in e]
        assert len(refused) == 3 and all("403" in e for e in refused), refused

        # a foreign Origin is refused even with the right token (a page of another site cannot drive it)
        for path in ("/", "/api/graph", "/static/studio.js"):
            r = page.request.get(f"{live.base}{path}?token={live.token}", headers={"Origin": "http://evil.example"})
            assert (r.status, r.text()) == (403, ORIGIN_REFUSED), path
        r = page.request.get(f"{live.base}/api/graph?token={live.token}", headers={"Origin": live.base})
        assert r.status == 200 and r.json()["name"] == "live_track"
        assert ws_handshake(f"{ws}?token={live.token}", "http://evil.example") == (403, ORIGIN_REFUSED)
        assert ws_handshake(f"{ws}?token={live.token}", live.base) == (101, "")
        # and a foreign Host (DNS rebinding)
        req = urllib.request.Request(f"{live.base}/?token={live.token}", headers={"Host": f"evil.example:{live.port}"})
        with pytest.raises(urllib.error.HTTPError) as refusal:
            urllib.request.urlopen(req, timeout=10)
        assert (refusal.value.code, refusal.value.read().decode()) == (403, HOST_REFUSED)

    def test_screenshot_for_the_readme(self, page, live, tmp_path):
        open_studio(page, live)
        # framed to show the whole first column (the pretension's slider) and the IK node beside the 3-D view
        page.evaluate("""([s, x, y]) => { const ds = studio.canvas.ds; ds.scale = s; ds.offset = [x / s, y / s];
            studio.canvas.setDirty(true, true); }""", [0.6, 30, 50])
        # the ik preview drawn: the robot's pose (struts, tendons, plates), not a point
        page.wait_for_function("""() => {
            const p = [...studio.ticks].reverse().find((t) => t.previews?.ik)?.previews.ik;
            return p && p.points.length >= 6 && p.segments.length > 0 && studio.viewport.previewCount >= 1
                && studio.viewport.objectCount() > 10; }""")
        # plot two outputs by clicking their values beside the ports
        for node, port in (("sense", "distance"), ("sense", "age")):
            page.wait_for_function("([n, p]) => studio.valueScreenPos(n, p) != null", arg=[node, port])
            page.mouse.click(*on_canvas(page, page.evaluate("([n, p]) => studio.valueScreenPos(n, p)", [node, port])))
        page.wait_for_function("() => studio.plots.ports.join() === 'sense.distance,sense.age'")
        wait_ticks(page, 40)
        # the lines are drawn: the plot's canvas holds pixels of the first series' colour (#4fc3f7)
        page.wait_for_function("""() => {
            const c = document.querySelector('#plot canvas');
            if (!c || !c.width) return false;
            const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
            let n = 0;
            for (let i = 0; i < d.length; i += 4)
              if (Math.abs(d[i] - 0x4f) < 24 && Math.abs(d[i + 1] - 0xc3) < 24 && Math.abs(d[i + 2] - 0xf7) < 24) n++;
            return n > 100; }""")
        page.wait_for_function("""() => { const v = [...document.querySelectorAll('#plot-legend .value')];
            return v.length === 2 && v.every((e) => /\\d/.test(e.textContent)); }""")
        page.mouse.move(VIEWPORT["width"] - 5, VIEWPORT["height"] - 5)    # no tooltip or hover in the picture
        shot = tmp_path / "studio.png"
        page.screenshot(path=str(shot))
        assert png_size(shot) == (VIEWPORT["width"], VIEWPORT["height"])
        target = os.environ.get(SCREENSHOT_ENV)
        if target:
            Path(target).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(shot, target)
        assert page.evaluate("studio.errors.length") == 0

    def test_slider_drag_moves_the_tendons_and_the_preview_then_saves_one_line(self, page, live):
        before_text = live.graph.read_text(encoding="utf-8")
        page.add_init_script(SEND_HOOK_JS)
        open_studio(page, live)
        page.wait_for_function("""() => studio.viewport.previewCount >= 1 && studio.view.values['ik.dL']
            && studio.view.values['winder.steps'] && studio.tickCount > 50""")
        start = page.evaluate("""() => ({
            dL: studio.view.values['ik.dL'].text, steps: studio.view.values['winder.steps'].text,
            points: JSON.stringify([...studio.ticks].reverse().find((t) => t.previews?.ik).previews.ik.points),
            widget: studio.graph.getNodeById('pretension').widgets.find((w) => w.name === 'value').value })""")
        scene_before = page.evaluate(SCENE_POINTS_JS)
        assert start["widget"] == 0.01 and len(scene_before) >= 18

        page.evaluate("studio.focusNode('pretension')")
        x, y = on_canvas(page, page.evaluate("studio.widgetScreenPos('pretension', 'value')"))
        page.mouse.move(x, y)
        page.mouse.down()
        for k in range(1, 9):
            page.mouse.move(x + 5 * k, y)
            # pace the drag by the page: each new slider value has gone out as a `set`
            page.wait_for_function("""() => {
                const w = studio.graph.getNodeById('pretension').widgets.find((w) => w.name === 'value');
                const sets = window.__sent.filter((s) => s.msg.op === 'set');
                return w.value === 0.01 || (sets.length && sets.at(-1).msg.value === w.value); }""")
        page.mouse.up()
        page.wait_for_function("() => window.__sent.some((s) => s.msg.op === 'save')")
        sent = page.evaluate("window.__sent")
        sets = [s for s in sent if s["msg"]["op"] == "set"]
        saves = [s["msg"] for s in sent if s["msg"]["op"] == "save"]
        assert len(sets) >= 3 and all(s["msg"]["target"] == "pretension.value" for s in sets), sent
        values = [s["msg"]["value"] for s in sets]
        assert values == sorted(values) and values[0] > 0.01, values
        final = values[-1]
        assert saves == [{"op": "save", "target": "pretension.value", "value": final}]

        # the tendon commands: the first tick message carrying the first new value (applied within a
        # second of the `set` leaving the page) carries new dL and steps, the preview within a few ticks
        first = sets[0]
        page.wait_for_function("""(v) => studio.ticks.some((t) => t.values['pretension.value']?.number === v)""",
                               arg=first["msg"]["value"])
        hit = page.evaluate("""(v) => studio.ticks.find((t) => t.values['pretension.value']?.number === v)""",
                            first["msg"]["value"])
        assert hit["tick"] - first["tick"] <= SET_TICKS, (first["tick"], hit["tick"])
        assert "ik.dL" in hit["values"] and "winder.steps" in hit["values"], sorted(hit["values"])
        assert hit["values"]["ik.dL"]["text"] != start["dL"] and hit["values"]["winder.steps"]["text"] != start["steps"]
        # the preview follows within a few ticks too (new geometry in the tick messages)
        moved_js = """(t0) => {
            let last = null;
            for (const t of studio.ticks) {
              const p = t.previews?.ik ? JSON.stringify(t.previews.ik.points) : null;
              if (t.tick >= t0 && p && last !== null && p !== last) return t.tick;
              if (p) last = p;
            }
            return null; }"""
        page.wait_for_function(moved_js, arg=hit["tick"])
        moved = page.evaluate(moved_js, hit["tick"])
        assert moved - hit["tick"] <= FEW_TICKS, (hit["tick"], moved)
        print(f"\nslider: first set sent at tick {first['tick']}; its value, dL and steps in the message of tick "
              f"{hit['tick']}; the preview moved at tick {moved}; {len(sets)} sets, saved {final}")
        # at the final value: every tendon shorter by about the pretension added, and the scene redrawn
        page.wait_for_function("(v) => studio.ticks.some((t) => t.values['pretension.value']?.number === v)", arg=final)
        at_final = page.evaluate("""(v) => { const i = studio.ticks.findIndex((t) => t.values['pretension.value']?.number === v);
            const merged = {}; for (const t of studio.ticks.slice(0, i + 1)) Object.assign(merged, t.values);
            return { dL: merged['ik.dL'].text, steps: merged['winder.steps'].text }; }""", final)
        d0, d1 = numbers(start["dL"]), numbers(at_final["dL"])
        s0, s1 = numbers(start["steps"]), numbers(at_final["steps"])
        added = final - 0.01
        assert len(d0) == len(d1) == 3 and all(b < a - added / 4 for a, b in zip(d0, d1)), (d0, d1, added)
        assert len(s0) == len(s1) == 3 and all(b < a for a, b in zip(s0, s1)), (s0, s1)
        page.wait_for_function("(before) => { const a = []; studio.viewport.scene.traverse((o) => { if (o.isPoints) "
                               "a.push(...o.geometry.attributes.position.array); }); return JSON.stringify(a) !== before; }",
                               arg=json.dumps(scene_before))

        # saved: exactly the one line, comments and everything else as they were
        page.wait_for_function("() => studio.messages.saved >= 1 && studio.state.version >= 2")
        after_text = live.graph.read_text(encoding="utf-8")
        old, new = before_text.splitlines(), after_text.splitlines()
        diff = [d for d in difflib.unified_diff(old, new, lineterm="", n=0) if not d.startswith(("---", "+++", "@@"))]
        assert diff == [f"-    params: {{value: 0.01}}", f"+    params: {{value: {final!r}}}"], diff
        assert [ln for ln in old if "#" in ln] == [ln for ln in new if "#" in ln]
        spec_old, spec_new = yaml.safe_load(before_text), yaml.safe_load(after_text)
        assert spec_new["nodes"]["pretension"]["params"]["value"] == final
        spec_new["nodes"]["pretension"]["params"]["value"] = 0.01
        assert spec_new == spec_old
        # the rebuilt canvas shows the saved value, and nothing was refused
        assert page.evaluate("studio.graph.getNodeById('pretension').widgets.find((w) => w.name === 'value').value") == final
        assert page.evaluate("studio.errors") == []


def numbers(text: str) -> list[float]:
    """The numbers of a summary's text: 'array (3,) int64 [-1086, -49, -393]' -> [-1086.0, -49.0, -393.0]."""
    inside = text[text.index("[") + 1:text.rindex("]")]
    return [float(v) for v in inside.split(",")]


def ws_handshake(url: str, origin: str) -> tuple[int, str]:
    """(101, "") if the websocket opened with this Origin, else (status, body) of the refusal.

    In a thread of its own: Playwright's sync API keeps an event loop running in this one.
    """
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        return pool.submit(asyncio.run, _ws_handshake(url, origin)).result(timeout=30)


async def _ws_handshake(url: str, origin: str) -> tuple[int, str]:
    import aiohttp

    async with aiohttp.ClientSession() as session:
        try:
            async with session.ws_connect(url, origin=origin, timeout=aiohttp.ClientWSTimeout(ws_close=5)) as ws:
                await ws.close()
                return 101, ""
        except aiohttp.WSServerHandshakeError as exc:
            async with session.get(url, headers={"Origin": origin}) as r:     # the same refusal, to read its text
                return exc.status, await r.text() if r.status == exc.status else f"<{r.status}>"


# --------------------------------------------------------------------------- #
# Edits that change the file: a studio of their own
# --------------------------------------------------------------------------- #

@pytest.fixture
def edited(tmp_path) -> StudioProcess:
    studio = StudioProcess(copy_graph(tmp_path / "edits", "live_track.yaml"), "--device", "mock")
    try:
        yield studio
    finally:
        studio.stop()


def expr_line(text: str, node: str) -> int:
    """The 1-based line of ``node``'s ``expr:`` in the file."""
    lines = text.splitlines()
    start = lines.index(f"  {node}:")
    return next(i for i in range(start, len(lines)) if lines[i].strip().startswith("expr:")) + 1


def test_expression_typo_is_refused_with_the_loaders_message_on_the_node(edited, page):
    path = edited.graph
    original = path.read_bytes()
    line = expr_line(original.decode(), "bend")
    where = re.compile(rf"{re.escape(path.name)}:{line}:\d+: node 'bend' \(core\.expression\): "
                       r".+ \[nodes\.bend\.params\.expr\]")
    open_studio(page, edited)
    wait_ticks(page, 10)
    version = page.evaluate("studio.state.version")

    # the page's own route (window.studio.send): the text widget's `save`, and the edit op
    assert page.evaluate("studio.send({ op: 'save', target: 'bend.expr', value: 'b + * 2' })") is True
    page.wait_for_function("() => studio.errors.length >= 1")
    assert page.evaluate("studio.send({ op: 'edit', edit: "
                         "{ kind: 'set_param', id: 'bend', name: 'expr', value: 'b + * 2' } })") is True
    page.wait_for_function("() => studio.errors.length >= 2")
    errors = page.evaluate("studio.errors")
    assert [(e["op"], e["node"]) for e in errors] == [("save", "bend"), ("edit", "bend")], errors
    for e in errors:
        assert where.fullmatch(e["message"]), e["message"]
        assert "unexpected '*'" in e["message"]
    # on the canvas: the message on the node (drawn in red under it) and in the error bar
    page.evaluate("studio.focusNode('bend')")
    node = page.evaluate("""() => { const n = studio.graph.getNodeById('bend');
        return { editError: n.fg.editError, state: n.fg.state, message: n.fg.message, body: n.bgcolor,
                 title: n.color, clockBody: studio.graph.getNodeById('clock').bgcolor }; }""")
    assert node["editError"] == errors[-1]["message"], node
    assert node["state"] != "error"           # refused: the node keeps running its old formula
    # ... and it is drawn red, as Grasshopper draws a failed component (its neighbours are not)
    assert (node["body"], node["title"]) == ("#dd4036", "#a61d15") and node["clockBody"] != "#dd4036", node
    assert page.is_visible("#edit-error") and errors[-1]["message"] in page.inner_text("#edit-error .text")
    page.wait_for_function("""() => {
        const n = studio.graph.getNodeById('bend'), ds = studio.canvas.ds, dpr = window.devicePixelRatio || 1;
        const [x, y] = ds.convertOffsetToCanvas([n.pos[0] + 2, n.pos[1] + n.size[1] + 9]);
        const d = document.getElementById('graph-canvas').getContext('2d')
          .getImageData(Math.round(x * dpr), Math.round(y * dpr), 1, 1).data;
        return d[0] > 40 && d[0] > d[1] + 25 && d[0] > d[2] + 25; }""")     # the message box, dark red
    # nothing was written, nothing replaced
    assert path.read_bytes() == original
    assert page.evaluate("studio.state.version") == version
    wait_ticks(page, 10)
    assert page.evaluate("studio.lastTick.version") == version

    # the same typo saved by a text editor: reported to the page, and the old graph keeps running
    page.evaluate("studio.view.clearEditErrors()")
    text = original.decode()
    assert text.count('"clip(b + gain *') == 1
    typo = path.with_name(path.name + ".new")           # written whole, then renamed over, as editors do
    typo.write_text(text.replace('"clip(b + gain *', '"clip(b + * gain *'), encoding="utf-8")
    os.replace(typo, path)
    page.wait_for_function("() => studio.errors.some((e) => e.op === 'reload')")
    reload = page.evaluate("studio.errors.find((e) => e.op === 'reload')")
    assert reload["node"] == "bend" and where.fullmatch(reload["message"]), reload
    assert page.evaluate("studio.graph.getNodeById('bend').fg.editError") == reload["message"]
    elapsed = page.evaluate("studio.view.values['clock.elapsed'].number")
    wait_ticks(page, 25)
    assert page.evaluate("studio.view.values['clock.elapsed'].number") > elapsed
    assert page.evaluate("studio.lastTick.version") == version and edited.alive()
    assert page.evaluate("studio.errors.length") == 3        # reported once, not once per poll


# --------------------------------------------------------------------------- #
# A 500-node graph
# --------------------------------------------------------------------------- #

LATTICE_WIDTH = 20
LATTICE_NODES = 500


def lattice_yaml() -> str:
    """500 nodes: a timer, a constant and a node of it (never changing), and a lattice of 497
    expressions, each row from the one before (each value is the tick count plus its row: every
    one changes every tick)."""
    lines = ["# generated by tests/test_studio_e2e.py: a lattice of core.expression nodes fed by a timer",
             "flowgraph: 1", "name: lattice500", "nodes:",
             "  clock: {type: core.timer}",
             "  k: {type: core.value, params: {value: 2.0}}",
             '  still: {type: core.expression, params: {expr: "k * 3"}, in: {k: k.value}}']
    w = LATTICE_WIDTH
    for i in range(LATTICE_NODES - 3):
        r, c = divmod(i, w)
        if r == 0:
            lines.append(f'  n{i}: {{type: core.expression, params: {{expr: "t + {c}"}}, in: {{t: clock.ticks}}}}')
        else:
            a, b = (r - 1) * w + c, (r - 1) * w + (c + 1) % w
            lines.append(f'  n{i}: {{type: core.expression, params: {{expr: "(a + b) // 2 + 1"}}, '
                         f'in: {{a: n{a}.result, b: n{b}.result}}}}')
    lines.append("run: {rate: 30}")
    return "\n".join(lines) + "\n"


@pytest.fixture
def lattice(tmp_path) -> StudioProcess:
    folder = tmp_path / "lattice"
    folder.mkdir()
    path = folder / "lattice.yaml"
    path.write_text(lattice_yaml(), encoding="utf-8")
    studio = StudioProcess(path)
    try:
        yield studio
    finally:
        studio.stop()


def test_500_nodes_load_and_get_at_most_one_update_per_tick(lattice, page, record_property):
    spec = yaml.safe_load(lattice.graph.read_text(encoding="utf-8"))
    assert len(spec["nodes"]) == LATTICE_NODES
    seconds = open_studio(page, lattice)
    timings = page.evaluate("studio.timings")
    record_property("goto_to_ready_s", round(seconds, 2))
    record_property("page_timings_ms", timings)
    print(f"\n500 nodes: goto -> window.studio.ready {seconds:.2f} s; page timings (ms) {timings}")
    got = page.evaluate(CANVAS_JS)
    assert sorted(n for n, _ in got["nodes"]) == sorted(spec["nodes"]) and got["total"] == LATTICE_NODES
    assert len(got["links"]) == len(wires_of(spec))

    page.wait_for_function("() => studio.tickCount >= 90", timeout=60_000)
    report = page.evaluate("""() => {
        const ticks = studio.ticks, seen = {}, problems = [];
        ticks.forEach((t, i) => {
          if (i && t.tick <= ticks[i - 1].tick) problems.push(`message ${i}: tick ${t.tick} after ${ticks[i - 1].tick}`);
          for (const [k, v] of Object.entries(t.values)) {
            if (k in seen && JSON.stringify(seen[k]) === JSON.stringify(v)) problems.push(`message ${i}: ${k} unchanged`);
            seen[k] = v;
          }
        });
        const later = ticks.slice(1);
        return { n: ticks.length, first: ticks[0].tick, last: ticks.at(-1).tick, problems,
                 firstHasStill: 'still.result' in ticks[0].values && 'k.value' in ticks[0].values,
                 laterWithStill: later.filter((t) => 'still.result' in t.values || 'k.value' in t.values).length,
                 laterWithout: ['n0.result', 'n496.result', 'clock.ticks']
                   .map((k) => later.filter((t) => !(k in t.values)).length),
                 version: studio.state.version, errors: studio.errors.length };
    }""")
    assert report["problems"] == [], report["problems"][:10]
    assert report["n"] <= report["last"] - report["first"] + 1, report      # at most one message per tick
    assert report["firstHasStill"], report                                  # the first message is complete ...
    assert report["laterWithStill"] == 0, report                            # ... later ones only what changed
    assert report["laterWithout"] == [0, 0, 0], report                      # (and what changes is in every one)
    assert report["version"] == 1 and report["errors"] == 0, report
