"""The studio's web server: the page's files, its three npm packages, and the websocket (aiohttp).

Design
------
Every request passes one middleware before any route, in this order:

1. **Host** must be ``127.0.0.1:PORT``, ``localhost:PORT`` or ``[::1]:PORT`` (with ``--host H``:
   ``H:PORT``), PORT being the port the request arrived on (read from the socket, so a server
   bound to port 0 needs no configuration).  Anything else is refused (DNS rebinding).
2. **Origin**, when present, must be ``http://`` + one of those hosts (a page of another site
   cannot drive the studio, nor open its websocket).
3. **Token**: ``?token=T`` or the cookie ``flowgraph_studio=T``, compared with
   :func:`hmac.compare_digest`.  ``GET /?token=T`` sets the cookie (HttpOnly, SameSite=Strict).

All three refuse with 403 and a one-line text body.  Routes: ``/`` (index.html), ``/static/...``
(:data:`STATIC`), ``/vendor/<pkg>/...`` (only ``@comfyorg/litegraph``, ``three`` and ``uplot``
under the repository's ``node_modules``; paths are resolved and must stay inside the package),
``/api/graph`` (the ``graph`` message as JSON), ``/image`` (see :func:`_image`) and ``/ws``.

Updates.  A :class:`Hub` per app listens to the :class:`~flowgraph.studio.session.Session` while
a page is connected (on the tick thread; it only hands messages to the asyncio loop, one
``call_soon_threadsafe`` at a time: ticks that arrive before the loop took the last batch merge
into it).  It keeps
the merged current state (for clients that connect later) and, per client, the pending delta:
each tick's delta is merged into it (the newest value of each key wins) and a single writer task
per client sends it, at most once per tick and at most ``max_rate`` times per second, less the
entries equal to what that client was last sent.  ``graph``,
``saved``, ``error`` and replies are queued to the same writer, so one client's messages never
interleave and a graph always precedes the ticks computed on it.
"""
from __future__ import annotations

import asyncio
import collections
import hmac
import json
import mimetypes
import os
import stat
import threading
from pathlib import Path
from typing import Any

from aiohttp import WSMsgType, web

from .session import Session, catalogue
from .values import IMAGE_TYPES

__all__ = ["make_app", "STATIC", "VENDOR_PACKAGES", "COOKIE", "vendor_root", "repo_root"]

STATIC = Path(__file__).resolve().parent / "static"
VENDOR_PACKAGES = ("@comfyorg/litegraph", "three", "uplot")
COOKIE = "flowgraph_studio"
TOKEN_REFUSED = "flowgraph studio: missing or wrong token"
HOST_REFUSED = "flowgraph studio: wrong Host header (the studio answers only to its own address)"
ORIGIN_REFUSED = "flowgraph studio: cross-origin request refused"
#: the environment variable that points at another node_modules folder
VENDOR_ENV = "FLOWGRAPH_STUDIO_VENDOR"

mimetypes.add_type("text/javascript", ".js")
mimetypes.add_type("text/javascript", ".mjs")
mimetypes.add_type("text/css", ".css")
mimetypes.add_type("application/wasm", ".wasm")

_HUB = web.AppKey("hub", object)
_SESSION = web.AppKey("session", Session)
_CONFIG = web.AppKey("config", dict)
_WARMING = web.AppKey("warming", object)


def repo_root() -> Path:
    """The repository: the folder that holds the ``flowgraph`` package."""
    return Path(__file__).resolve().parent.parent.parent


def vendor_root() -> Path:
    """The ``node_modules`` folder the page's packages are served from (``$FLOWGRAPH_STUDIO_VENDOR`` if set)."""
    env = os.environ.get(VENDOR_ENV)
    return Path(env).resolve() if env else repo_root() / "node_modules"


# --------------------------------------------------------------------------- #
# Checks
# --------------------------------------------------------------------------- #

def _allowed_hosts(request: web.Request) -> set[str]:
    sock = request.transport.get_extra_info("sockname") if request.transport else None
    port = sock[1] if sock else None
    bind = request.app[_CONFIG]["host"]
    if bind and bind not in ("127.0.0.1", "localhost", "::1"):
        names = [f"[{bind}]" if ":" in bind else bind]
    else:
        names = ["127.0.0.1", "localhost", "[::1]"]
    return {f"{n}:{port}" for n in names}


def _token_ok(request: web.Request) -> bool:
    token = request.app[_CONFIG]["token"].encode()
    for given in (request.query.get("token"), request.cookies.get(COOKIE)):
        if given is not None and hmac.compare_digest(given.encode(), token):
            return True
    return False


@web.middleware
async def _guard(request: web.Request, handler: Any) -> web.StreamResponse:
    hosts = _allowed_hosts(request)
    if request.host not in hosts:
        return web.Response(status=403, text=HOST_REFUSED)
    origin = request.headers.get("Origin")
    if origin is not None and origin not in {f"http://{h}" for h in hosts}:
        return web.Response(status=403, text=ORIGIN_REFUSED)
    if not _token_ok(request):
        return web.Response(status=403, text=TOKEN_REFUSED)
    response = await handler(request)
    response.headers.setdefault("Cache-Control", "no-store")
    response.headers.setdefault("X-Content-Type-Options", "nosniff")
    return response


# --------------------------------------------------------------------------- #
# Files
# --------------------------------------------------------------------------- #

def _file_in(folder: Path, relative: str) -> Path:
    """``folder/relative`` if it is a file inside ``folder`` (symlinks and ``..`` resolved), else 404."""
    base = folder.resolve()
    try:
        path = (base / relative).resolve()
    except (OSError, ValueError):
        raise web.HTTPNotFound(text="flowgraph studio: no such file") from None
    if base != path and base not in path.parents or not path.is_file():
        raise web.HTTPNotFound(text="flowgraph studio: no such file")
    return path


async def _index(request: web.Request) -> web.StreamResponse:
    path = request.app[_CONFIG]["static"] / "index.html"
    if not path.is_file():
        return web.Response(status=500, text="flowgraph studio: the page (flowgraph/studio/static/index.html) is missing")
    response = web.FileResponse(path, headers={"Content-Type": "text/html; charset=utf-8"})
    given = request.query.get("token")
    if given is not None:
        response.set_cookie(COOKIE, given, httponly=True, samesite="Strict", path="/")
    return response


async def _static(request: web.Request) -> web.StreamResponse:
    return web.FileResponse(_file_in(request.app[_CONFIG]["static"], request.match_info["path"]))


async def _vendor(request: web.Request) -> web.StreamResponse:
    tail = request.match_info["path"]
    for pkg in VENDOR_PACKAGES:
        if tail.startswith(pkg + "/"):
            root = request.app[_CONFIG]["vendor"] / pkg
            return web.FileResponse(_file_in(root, tail[len(pkg) + 1:]))
    raise web.HTTPNotFound(text=f"flowgraph studio: /vendor serves only {', '.join(VENDOR_PACKAGES)}")


async def _api_graph(request: web.Request) -> web.StreamResponse:
    return web.json_response(request.app[_SESSION].graph_message, dumps=_dumps)


#: the largest image file ``/image`` serves (bytes)
IMAGE_LIMIT = 64 << 20
#: an SVG opened on its own must not run script in the studio's origin
IMAGE_CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'; sandbox"
_IMAGE_MAGIC = {"image/png": (b"\x89PNG\r\n\x1a\n",), "image/jpeg": (b"\xff\xd8\xff",),
                "image/gif": (b"GIF87a", b"GIF89a")}


class _NotServed(Exception):
    """Why ``/image`` refuses (the 404's one-line text)."""


def _read_image(path: str) -> tuple[bytes, str]:
    """The bytes and content type of ``path`` if it is a regular image file (suffix and content agree)."""
    name = os.path.basename(path)
    real = os.path.realpath(path)
    ctype = IMAGE_TYPES.get(os.path.splitext(real)[1].lower())
    if ctype is None or ctype != IMAGE_TYPES.get(os.path.splitext(path)[1].lower()):
        raise _NotServed(f"{name} is not an image file (.png, .svg, .jpg, .gif, .webp)")
    try:     # O_NONBLOCK: a FIFO named like an image must not hang the open
        fd = os.open(real, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOFOLLOW", 0))
    except OSError as exc:
        raise _NotServed(f"{name}: {exc.strerror or 'cannot be opened'}") from None
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fh.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise _NotServed(f"{name} is not a regular file")
        if st.st_size > IMAGE_LIMIT:
            raise _NotServed(f"{name} is larger than {IMAGE_LIMIT >> 20} MiB")
        try:
            data = fh.read(IMAGE_LIMIT + 1)
        except OSError as exc:
            raise _NotServed(f"{name}: {exc.strerror or 'cannot be read'}") from None
    head = data[:4096]
    magic = _IMAGE_MAGIC.get(ctype)
    if (magic is not None and not data.startswith(magic)) or \
            (ctype == "image/webp" and not (data[:4] == b"RIFF" and data[8:12] == b"WEBP")) or \
            (ctype == "image/svg+xml" and b"<svg" not in head):
        raise _NotServed(f"{name} does not hold {ctype} data (not written yet, or not an image)")
    return data, ctype


async def _image(request: web.Request) -> web.StreamResponse:
    """``/image?node=ID&port=PORT&index=I``: the image file that output's current value names.

    Only a path the output's value names now (a str, or item I of a list of str), and only an
    existing regular image file, is served; anything else is a 404 with the reason.  The value is
    read through :meth:`Session.output_images` (a plain read of the scheduler's slot).
    """
    q = request.query
    node, port = q.get("node", ""), q.get("port", "")
    try:
        if not node or not port:
            raise _NotServed("/image needs ?node=ID&port=PORT (and &index=I for a list of paths)")
        try:
            index = int(q.get("index", "0"))
        except ValueError:
            raise _NotServed(f"index must be an integer, not {q.get('index')!r}") from None
        try:
            paths = request.app[_SESSION].output_images(node, port)
        except (KeyError, AttributeError):
            raise _NotServed(f"no output {node}.{port}") from None
        if not paths or index not in paths:
            raise _NotServed(f"the value of {node}.{port} has no image path at index {index}")
        data, ctype = await asyncio.get_running_loop().run_in_executor(None, _read_image, paths[index])
    except _NotServed as exc:
        return web.Response(status=404, text=f"flowgraph studio: {str(exc).splitlines()[0]}")
    return web.Response(body=data, headers={"Content-Type": ctype, "Cache-Control": "no-store",
                                            "Content-Security-Policy": IMAGE_CSP})


def _dumps(message: Any) -> str:
    return json.dumps(message, default=str, separators=(",", ":"))


# --------------------------------------------------------------------------- #
# Updates
# --------------------------------------------------------------------------- #

_DELTA_KEYS = ("status", "values", "previews", "live")
_TICK_SCALARS = ("tick", "rate", "p50_ms", "p99_ms", "version")


def _empty_state() -> dict[str, Any]:
    return {k: {} for k in _DELTA_KEYS}


def _merge(into: dict[str, Any], delta: dict[str, Any]) -> None:
    for k in _DELTA_KEYS:
        part = delta.get(k)
        if part:
            into[k].update(part)
    for k in _TICK_SCALARS:
        if k in delta:
            into[k] = delta[k]


class _Client:
    """One websocket: its pending tick state and its one writer task."""

    def __init__(self, ws: web.WebSocketResponse, max_rate: float):
        self.ws = ws
        self.period = 1.0 / max_rate if max_rate > 0 else 0.0
        self.direct: collections.deque[str] = collections.deque()
        self.pending = _empty_state()
        self.sent = _empty_state()            # what this client was last sent, per key
        self.dirty = False
        self.last_tick_sent = -1
        self.last_send = -1e9
        self.wake = asyncio.Event()
        self.sent_ticks = 0

    def push(self, message: dict[str, Any]) -> None:
        self.direct.append(_dumps(message))
        self.wake.set()

    def reset(self) -> None:
        """A new graph: nothing pending, nothing known to have been sent."""
        self.pending = _empty_state()
        self.sent = _empty_state()
        self.dirty = False

    def _changed_only(self) -> dict[str, dict[str, Any]]:
        """The pending entries that differ from what this client was last sent (A -> B -> A is no change)."""
        out = {}
        for k in _DELTA_KEYS:
            sent = self.sent[k]
            part = {key: v for key, v in self.pending[k].items() if key not in sent or sent[key] != v}
            sent.update(part)
            out[k] = part
        return out

    def add_tick(self, delta: dict[str, Any]) -> None:
        _merge(self.pending, delta)
        self.dirty = True
        self.wake.set()

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        while not self.ws.closed:
            await self.wake.wait()
            self.wake.clear()
            while self.direct:
                await self.ws.send_str(self.direct.popleft())
            if not self.dirty or self.pending.get("tick", -1) <= self.last_tick_sent:
                continue
            delay = self.last_send + self.period - loop.time()
            if delay > 0:                       # too soon: merge what comes meanwhile, then send
                await asyncio.sleep(delay)
                self.wake.set()
                continue
            message = {"type": "tick", **{k: self.pending[k] for k in _TICK_SCALARS if k in self.pending},
                       **self._changed_only()}
            self.last_tick_sent = self.pending.get("tick", -1)
            self.pending = _empty_state()
            self.dirty = False
            self.last_send = loop.time()
            self.sent_ticks += 1
            await self.ws.send_str(_dumps(message))


class Hub:
    """The session's messages, handed over to the asyncio loop and fanned out to the clients."""

    def __init__(self, session: Session, max_rate: float):
        self.session = session
        self.max_rate = max_rate
        self.clients: set[_Client] = set()
        self.current = _empty_state()
        self.loop: asyncio.AbstractEventLoop | None = None
        # messages from the tick thread not yet dispatched; one hand-off to the loop at a time, so
        # a fast tick neither floods the loop's self-pipe (where signals arrive too) nor queues a
        # call per tick: ticks that come meanwhile merge into the last one waiting
        self._inbox: list[tuple[str, dict[str, Any]]] = []
        self._inbox_lock = threading.Lock()
        self.listening = False

    def listener(self, kind: str, message: dict[str, Any]) -> None:
        """Called on the tick thread: hand over only (merged into what is waiting, if anything is)."""
        loop = self.loop
        if loop is None or loop.is_closed():
            return
        with self._inbox_lock:
            inbox = self._inbox
            if kind == "tick" and inbox and inbox[-1][0] == "tick":
                last = inbox[-1][1]
                if last.get("_merged") is None:
                    last = {**_empty_state(), **{k: v for k, v in last.items() if k not in _DELTA_KEYS},
                            "_merged": True}
                    _merge(last, inbox[-1][1])
                    inbox[-1] = ("tick", last)
                _merge(last, message)
                return
            inbox.append((kind, message))
            if len(inbox) > 1:
                return                       # a flush is on its way
        try:
            loop.call_soon_threadsafe(self._flush)
        except RuntimeError:                 # the loop closed meanwhile
            pass

    def _flush(self) -> None:
        with self._inbox_lock:
            inbox, self._inbox = self._inbox, []
        for kind, message in inbox:
            message.pop("_merged", None)
            self.dispatch(kind, message)

    def dispatch(self, kind: str, message: dict[str, Any]) -> None:
        if kind == "tick":
            _merge(self.current, message)
            for c in self.clients:
                c.add_tick(message)
            return
        if kind == "graph":
            self.current = _empty_state()
            for c in self.clients:
                c.reset()
        for c in self.clients:
            c.push(message)

    def join(self, client: _Client) -> None:
        self.clients.add(client)
        if not self.listening:
            # the session builds deltas only while someone is listening: with no page open the
            # studio's tick costs what flowgraph run's does; the first delta after this is complete
            self.listening = True
            self.current = _empty_state()
            self.session.add_listener(self.listener)
            return
        if "tick" in self.current:
            client.pending = {k: (dict(v) if isinstance(v, dict) else v) for k, v in self.current.items()}
            client.dirty = True
            client.wake.set()

    def leave(self, client: _Client) -> None:
        self.clients.discard(client)
        if not self.clients and self.listening:
            self.listening = False
            self.session.remove_listener(self.listener)


async def _ws(request: web.Request) -> web.StreamResponse:
    session: Session = request.app[_SESSION]
    hub: Hub = request.app[_HUB]
    # no permessage-deflate: the page is on this machine (bytes are cheap, the tick's CPU is not), and
    # aiohttp compresses big frames in a task of its own whose error is never retrieved when the
    # page goes away mid-send
    ws = web.WebSocketResponse(heartbeat=30.0, max_msg_size=16 << 20, compress=False)
    await ws.prepare(request)
    client = _Client(ws, hub.max_rate)
    writer = asyncio.create_task(client.run())
    try:
        loop = asyncio.get_running_loop()
        # the graph first: the page draws it at once; the catalogue (search box, tooltips) may still be
        # loading every plugin, and follows when it is there
        client.push(session.graph_message)
        hub.join(client)
        client.push(await loop.run_in_executor(None, catalogue, session.node_paths))
        async for msg in ws:
            if msg.type != WSMsgType.TEXT:
                continue
            try:
                data = json.loads(msg.data)
            except ValueError as exc:
                client.push({"type": "error", "op": None, "node": None, "message": f"not JSON: {exc}"})
                continue
            reply = await session.handle(data)
            if reply is not None:
                client.push(reply)
    finally:
        hub.leave(client)
        writer.cancel()
        try:
            await writer
        except (asyncio.CancelledError, ConnectionError, RuntimeError):
            pass
    return ws


# --------------------------------------------------------------------------- #
# The app
# --------------------------------------------------------------------------- #

def make_app(session: Session, *, token: str, host: str | None = None, vendor: Path | None = None,
             static: Path | None = None, max_rate: float | None = None) -> web.Application:
    """The studio's aiohttp application for a started :class:`Session` (see the module docstring).

    ``host`` is the ``--host`` address when it is not the loopback default; ``vendor`` the
    ``node_modules`` folder (default :func:`vendor_root`), ``static`` the page's folder (default
    :data:`STATIC`), ``max_rate`` the tick messages per second and client (default the session's).
    """
    app = web.Application(middlewares=[_guard])
    app[_SESSION] = session
    app[_CONFIG] = {"token": token, "host": host, "vendor": Path(vendor or vendor_root()),
                    "static": Path(static or STATIC)}
    hub = Hub(session, session.max_rate if max_rate is None else max_rate)
    app[_HUB] = hub

    async def started(app: web.Application) -> None:
        hub.loop = asyncio.get_running_loop()
        # the node catalogue (every plugin imported: about a second) is built now, while nobody waits,
        # rather than by the first page's connection; later ones find it cached
        warming = hub.loop.run_in_executor(None, catalogue, session.node_paths)
        warming.add_done_callback(lambda f: f.cancelled() or f.exception())   # a failure shows at connect
        app[_WARMING] = warming

    async def stopping(app: web.Application) -> None:
        session.remove_listener(hub.listener)
        for c in list(hub.clients):
            await c.ws.close()

    app.on_startup.append(started)
    app.on_shutdown.append(stopping)
    app.router.add_get("/", _index)
    app.router.add_get("/static/{path:.+}", _static)
    app.router.add_get("/vendor/{path:.+}", _vendor)
    app.router.add_get("/api/graph", _api_graph)
    app.router.add_get("/image", _image)
    app.router.add_get("/ws", _ws)
    return app


def hub_of(app: web.Application) -> Hub:
    """The app's :class:`Hub` (for tests and tools)."""
    return app[_HUB]
