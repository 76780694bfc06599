"""Back-ends by URL: one opener, :func:`open_link`, picks what to connect to by the device's scheme.

Design (pyserial's ``serial_for_url``, STYLE.md item 7): a device is a URL, and its scheme names
a :class:`Backend` in a registry that plugins extend.  A back-end's ``open(url)`` starts what the
device needs (a mock board, an emulator) and returns an :class:`Endpoint`: where the port is now
(asked again at every reconnect, so a board re-plugged at a new path is found again), the board's
handle, and how to stop what was started.  The :class:`~flowgraph_nodes.live.link.Link` then opens
that port with pyserial and knows nothing of the back-end.

Schemes, found in this order (the first that knows the scheme wins; no if-chain):

1. registered with :func:`register_backend`: ``mock://[NAME]`` (an in-process
   :class:`~flowgraph_nodes.live.mockboard.MockBoard` on a pty; boards of different names are
   separate) and a bare port path (``/dev/ttyACM0``, ``COM3``; the board resets when the port opens);
2. the entry-point group ``flowgraph.serial_backends`` (name: the scheme; value: a
   :class:`Backend` or an ``open(url)`` callable), loaded when its scheme is first asked for:
   ``sim://`` (the real firmware in simavr, from ``flowgraph_firmware.sim.backend``);
3. every pyserial URL handler (``socket://host:port``, ``rfc2217://``, ``loop://``, ``spy://``,
   ``hwgrep://``, ...), opened by ``serial.serial_for_url``.

Short names graphs use are aliases: ``mock`` is ``mock://``, ``mock:NAME`` is ``mock://NAME``,
``sim`` is ``sim://`` (:func:`canonical_device`).  An unknown scheme raises
:class:`~flowgraph_nodes.live.errors.UnknownScheme` listing the known ones; a back-end (or a
pyserial handler) that fails to import raises :class:`~flowgraph_nodes.live.errors.BackendError`
with the ImportError as its cause, never "unknown protocol".

Examples
--------
>>> canonical_device("mock:arm"), canonical_device("sim"), canonical_device("/dev/ttyACM0")
('mock://arm', 'sim://', '/dev/ttyACM0')
>>> scheme_of("socket://localhost:7000"), scheme_of("COM3")
('socket', '')
>>> find_backend("loop").scheme
'loop'
"""
from __future__ import annotations

import importlib
import importlib.util
import pkgutil
import threading
from dataclasses import dataclass
from importlib import metadata
from typing import Any, Callable, Iterator

from .errors import BackendError, UnknownScheme
from .link import Link

__all__ = ["Backend", "Endpoint", "ENTRY_POINT_GROUP", "SHORT_NAMES", "PORT", "DEVICE_DOC", "register_backend",
           "unregister_backend", "find_backend", "known_schemes", "canonical_device", "scheme_of", "open_endpoint",
           "open_link", "missing"]

#: the entry-point group plugins declare back-ends in (name: the scheme)
ENTRY_POINT_GROUP = "flowgraph.serial_backends"

#: schemes a device may name without ``://``: ``NAME`` is ``NAME://``, ``NAME:REST`` is ``NAME://REST``
SHORT_NAMES = frozenset({"mock", "sim"})

#: what a ``device`` param takes (its help text in the live nodes)
DEVICE_DOC = "mock, mock:NAME, sim, a port path or a URL (mock://NAME, sim://, socket://HOST:PORT, ...)"

#: the registry key of bare port paths (``/dev/ttyACM0``, ``COM3``): the empty scheme
PORT = ""


def _nothing() -> None:
    pass


def _runs_anywhere() -> str | None:
    return None


@dataclass
class Endpoint:
    """What a back-end hands to the link.

    Attributes
    ----------
    locate
        The pyserial URL or port path to open now, or None while the port is absent; called at
        every (re)connect.
    board
        The handle of a board the back-end started (a ``MockBoard``, an ``EmulatedBoard``), for tests.
    close
        Stops what the back-end started; called once when the link closes.
    resets_on_open
        The board resets when its port opens (as an Uno does): the link waits for its banner.
    """

    locate: Callable[[], str | None]
    board: Any = None
    close: Callable[[], None] = _nothing
    resets_on_open: bool = False


@dataclass(frozen=True)
class Backend:
    """One way to reach a board: ``open(url)`` gives an :class:`Endpoint`.

    ``missing()`` says why the back-end cannot run here (None when it can), before anything is
    started; ``doc`` is one line for listings.
    """

    scheme: str
    open: Callable[..., Endpoint]
    missing: Callable[[], str | None] = _runs_anywhere
    doc: str = ""
    #: a simulated board: ``open(url, scene=PATH)`` builds its world from a scene file
    takes_scene: bool = False


_registry: dict[str, Backend] = {}
_lock = threading.Lock()


def register_backend(scheme: str, opener: Callable[[str], Endpoint] | Backend, *,
                     missing: Callable[[], str | None] | None = None, doc: str = "", replace: bool = False) -> Backend:
    """Make ``scheme://...`` devices open through ``opener`` (an ``open(url)`` callable or a :class:`Backend`).

    Raises
    ------
    ValueError
        If the scheme is already registered (pass ``replace=True`` to override it).

    Examples
    --------
    >>> b = register_backend("doc-example", lambda url: Endpoint(lambda: "loop://"))
    >>> find_backend("DOC-EXAMPLE") is b
    True
    >>> unregister_backend("doc-example")
    """
    scheme = scheme.lower()
    backend = opener if isinstance(opener, Backend) else Backend(scheme, opener, missing or _runs_anywhere, doc)
    with _lock:
        if scheme in _registry and not replace:
            raise ValueError(f"a back-end for {scheme}:// is already registered ({_registry[scheme].doc or _registry[scheme].open!r})")
        _registry[scheme] = backend
    return backend


def unregister_backend(scheme: str) -> None:
    """Forget a registered back-end (tests; an entry point is found again on the next use)."""
    with _lock:
        _registry.pop(scheme.lower(), None)


# -- device strings ---------------------------------------------------------------------------------
def canonical_device(device: str) -> str:
    """The device as a URL: aliases expanded (``mock`` -> ``mock://``, ``mock:NAME`` -> ``mock://NAME``)."""
    name, sep, rest = device.partition(":")
    if name in SHORT_NAMES and not rest.startswith("//"):
        return f"{name}://{rest}"
    return device


def scheme_of(device: str) -> str:
    """The scheme of a device (lower case; ``""`` for a bare port path)."""
    url = canonical_device(device)
    scheme, sep, _ = url.partition("://")
    return scheme.lower() if sep else PORT


# -- finding a back-end -----------------------------------------------------------------------------
def _registered(scheme: str) -> Backend | None:
    return _registry.get(scheme)


def _entry_points() -> list[metadata.EntryPoint]:
    return list(metadata.entry_points(group=ENTRY_POINT_GROUP))


def _from_entry_point(scheme: str) -> Backend | None:
    """The back-end a plugin declares for ``scheme``, imported now and registered."""
    for ep in _entry_points():
        if ep.name.lower() != scheme:
            continue
        try:
            value = ep.load()
        except ImportError as exc:
            raise BackendError(f"the back-end for {scheme}:// ({ep.value}, entry point group {ENTRY_POINT_GROUP}) "
                               f"failed to import: {type(exc).__name__}: {exc}") from exc
        if not isinstance(value, Backend) and not callable(value):
            raise BackendError(f"the entry point {ep.name} = {ep.value} ({ENTRY_POINT_GROUP}) is neither a Backend "
                               f"nor an open(url) callable: {value!r}")
        with _lock:
            return _registry.setdefault(scheme, value if isinstance(value, Backend) else Backend(scheme, value))
    return None


def _pyserial_handler_modules() -> Iterator[tuple[str, str]]:
    """(scheme, module name) of every pyserial URL handler (not imported)."""
    import serial
    for package in serial.protocol_handler_packages:
        try:
            pkg = importlib.import_module(package)
        except ImportError:      # a package listed by a plugin and absent: pyserial skips it too
            continue
        for info in pkgutil.iter_modules(getattr(pkg, "__path__", [])):
            if info.name.startswith("protocol_"):
                yield info.name[len("protocol_"):], f"{package}.{info.name}"


def _from_pyserial(scheme: str) -> Backend | None:
    """pyserial's handler for ``scheme``, imported here first so that an ImportError shows as such."""
    for name, module in _pyserial_handler_modules():
        if name != scheme:
            continue
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise BackendError(f"pyserial's handler for {scheme}:// ({module}) failed to import: "
                               f"{type(exc).__name__}: {exc}") from exc
        return Backend(scheme, _open_pyserial_url, doc=f"pyserial's {module}")
    return None


_FINDERS = (_registered, _from_entry_point, _from_pyserial)


def find_backend(scheme: str) -> Backend:
    """The back-end of a scheme (see the module docstring for the order).

    Raises
    ------
    UnknownScheme
        If nothing knows the scheme.
    BackendError
        If the back-end that knows it cannot be imported.
    """
    scheme = scheme.lower()
    for finder in _FINDERS:
        backend = finder(scheme)
        if backend is not None:
            return backend
    raise UnknownScheme(f"{scheme}://", scheme, known_schemes())


def known_schemes() -> list[str]:
    """Every scheme a device may use: registered, declared by plugins and pyserial's (sorted)."""
    names = set(_registry) | {ep.name.lower() for ep in _entry_points()}
    names |= {name for name, _ in _pyserial_handler_modules()}
    return sorted(names - {PORT})


# -- opening ----------------------------------------------------------------------------------------
def _backend_of(device: str) -> Backend:
    """:func:`find_backend` of the device's scheme; an unknown scheme's error names the device."""
    try:
        return find_backend(scheme_of(device))
    except UnknownScheme as exc:
        raise UnknownScheme(device, exc.scheme, exc.known) from None


def open_endpoint(device: str, scene: str | None = None) -> Endpoint:
    """Start what ``device`` needs and say where its port is (see the module docstring).

    ``scene`` (a scene file) is the world of a simulated board (``takes_scene``); a real board has
    its own world, so other back-ends ignore it.
    """
    backend = _backend_of(device)
    if scene and backend.takes_scene:
        return backend.open(canonical_device(device), scene=scene)
    return backend.open(canonical_device(device))


def open_link(device: str, scene: str | None = None, **options: Any) -> Link:
    """A new, started :class:`~flowgraph_nodes.live.link.Link` to ``device`` (not shared: see
    :func:`flowgraph_nodes.live.sharing.acquire`); ``options`` are the link's keyword arguments,
    ``scene`` a simulated board's world (:func:`open_endpoint`).

    ``wait_banner`` defaults to the back-end's ``resets_on_open``.
    """
    endpoint = open_endpoint(device, scene)
    options.setdefault("wait_banner", endpoint.resets_on_open)
    try:
        link = Link(endpoint.locate, name=device, board=endpoint.board, on_close=endpoint.close, **options)
    except Exception:
        endpoint.close()            # bad options: stop the board that was started for nothing
        raise
    return link.start()


def missing(device: str) -> str | None:
    """Why ``device`` cannot be opened here (None when its back-end can run), without starting anything."""
    try:
        return _backend_of(device).missing()
    except BackendError as exc:
        return str(exc)


# -- the built-in back-ends -------------------------------------------------------------------------
def _open_mock(url: str, scene: str | None = None) -> Endpoint:
    """``mock://[NAME]``: a fresh mock board on a pty (the name only keeps boards apart), in ``scene``'s world."""
    from .mockboard import MockBoard
    from .scene import load_scene
    board = MockBoard(scene=load_scene(scene) if scene else None).start()
    return Endpoint(lambda: board.path, board=board, close=board.stop)


def _open_port_path(path: str) -> Endpoint:
    """A serial port by path; a real Uno resets when its port opens, so wait for the banner."""
    return Endpoint(lambda: path, resets_on_open=True)


#: pyserial schemes that reach a board over a network or a loopback: opening them resets nothing
_NO_RESET_SCHEMES = frozenset({"socket", "rfc2217", "loop"})


def _open_pyserial_url(url: str) -> Endpoint:
    """Any pyserial URL, passed to ``serial.serial_for_url`` as it is."""
    return Endpoint(lambda: url, resets_on_open=scheme_of(url) not in _NO_RESET_SCHEMES)


register_backend("mock", Backend("mock", _open_mock, doc="an in-process mock board on a pty (mock://NAME for separate "
                                                        "boards)", takes_scene=True))
register_backend(PORT, _open_port_path, doc="a serial port by path (/dev/ttyACM0, COM3)")
