"""``flowgraph studio``: a browser canvas on a running graph file (Grasshopper's canvas for flowgraph).

The pieces (each module's docstring has its design):

- :mod:`.session`   the model: the file, its running graph (its own tick thread), edits through the
                    file text, validation exactly as ``flowgraph validate``, undo/redo, reloads, and
                    per-tick deltas of values, statuses, previews and live links;
- :mod:`.roundtrip` the edits, as pure functions on the YAML text (only the edited text changes);
- :mod:`.layout`    the automatic layout of nodes without a ``ui`` position;
- :mod:`.values`    value summaries, slider ranges and preview geometry for the page;
- :mod:`.server`    the aiohttp app: the page, its npm packages, the websocket, and the token,
                    Host and Origin checks.

The engine knows nothing of the studio (and the studio nothing of robots): the page's node
library and previews come from the registry and from values' own ``flowgraph_preview()`` and
``studio_info()`` methods.
"""
from __future__ import annotations

import asyncio
import os
import secrets
import signal
import sys
from typing import Any, Iterable, Sequence

__all__ = ["serve", "missing_vendor_message"]

#: the file whose presence says the npm packages are installed
VENDOR_PROBE = os.path.join("three", "build", "three.module.js")


def missing_vendor_message() -> str | None:
    """The message to exit with when the page's npm packages are not installed, else None."""
    from .server import VENDOR_ENV, repo_root, vendor_root

    vendor = vendor_root()
    if (vendor / VENDOR_PROBE).is_file():
        return None
    where = vendor.parent if os.environ.get(VENDOR_ENV) else repo_root()
    return f"the studio's page needs its npm packages: run `npm ci` in {where}"


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host else host


def serve(path: str, *, host: str = "127.0.0.1", port: int = 0, device: str | None = None,
          open_browser: bool = True, nodes: Sequence[str] = (),
          param_all: Iterable[tuple[str, str, Any]] = ()) -> int:
    """Open ``path`` in the studio and serve until Ctrl-C or SIGTERM; the exit code.

    Prints ``flowgraph studio: http://HOST:PORT/?token=TOKEN`` (flushed) once listening.
    ``device`` is ``flowgraph run --device``'s shorthand for ``param_all=[("--device D", "device", D)]``.

    Raises
    ------
    GraphValidationError, FlowgraphError, OSError
        The file cannot be opened or is invalid (the CLI prints it and exits 2).
    """
    message = missing_vendor_message()
    if message is not None:
        print(message, file=sys.stderr)
        return 2
    from .server import make_app
    from .session import Session

    settings = list(param_all)
    if device is not None:
        settings.append((f"--device {device}", "device", device))
    session = Session(path, param_all=settings, nodes=nodes)
    session.load()
    session.start()
    token = secrets.token_urlsafe(24)
    try:
        asyncio.run(_serve(make_app(session, token=token, host=None if host == "127.0.0.1" else host),
                           host, port, token, open_browser))
    except KeyboardInterrupt:
        pass
    finally:
        session.stop()
    return 0


async def _serve(app: Any, host: str, port: int, token: str, open_browser: bool) -> None:
    from aiohttp import web

    runner = web.AppRunner(app, handle_signals=False)
    await runner.setup()
    site = web.TCPSite(runner, host, port)
    await site.start()
    bound = runner.addresses[0][1] if runner.addresses else port
    url = f"http://{_url_host(host)}:{bound}/?token={token}"
    print(f"flowgraph studio: {url}", flush=True)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, stop.set)
        except (NotImplementedError, RuntimeError):   # not the main thread, or no signals here
            pass
    if open_browser:
        import webbrowser

        loop.run_in_executor(None, webbrowser.open, url)
    try:
        await stop.wait()
    finally:
        await runner.cleanup()
