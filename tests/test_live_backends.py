"""Back-ends by URL (flowgraph_nodes.live.backends): the registry, the aliases, and one conformance
class every back-end that runs here must pass (STYLE.md item 10).

The back-ends: ``mock://`` (an in-process mock board), a bare port path (the mock board's pty),
``socket://`` (a small TCP server here bridging to a mock board's pty: a board on the network),
a scheme registered by a plugin, and ``sim://`` (the real firmware in simavr; skipped with the
reason when the toolchain is missing).  ``loop://`` cannot handshake (it echoes the host's own
commands back), so it has a test of its own.  Every wait polls (``wait_until``), no fixed sleeps.
"""
from __future__ import annotations

import ast
import dataclasses
import select
import socket
import sys
import threading
from importlib import metadata
from pathlib import Path

import pytest

from flowgraph_nodes.live import backends
from flowgraph_nodes.live import protocol as sp
from flowgraph_nodes.live.backends import Backend, Endpoint
from flowgraph_nodes.live.errors import BackendError, UnknownScheme
from flowgraph_nodes.live.mockboard import MockBoard
from polling import wait_until

ROOT = Path(__file__).resolve().parents[1]


# -- a board on the network -------------------------------------------------------------------------
class TcpBridge:
    """A TCP server on localhost whose client is wired to a mock board's pty (one client at a time)."""

    def __init__(self, board: MockBoard):
        import serial
        self._serial = serial
        self.board = board
        self.server = socket.create_server(("127.0.0.1", 0))
        self.server.settimeout(0.05)
        self.port = self.server.getsockname()[1]
        self.connections = 0
        self._client: socket.socket | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="tcp-bridge", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"socket://127.0.0.1:{self.port}"

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self.server.accept()
            except (socket.timeout, OSError):
                continue
            self.connections += 1
            self._bridge(conn)

    def _bridge(self, conn: socket.socket) -> None:
        pty = self._serial.serial_for_url(self.board.path, baudrate=sp.BAUDRATE, timeout=0)
        self._client = conn
        try:
            while not self._stop.is_set():
                ready, _, _ = select.select([conn, pty.fileno()], [], [], 0.05)
                if conn in ready:
                    data = conn.recv(4096)
                    if not data:
                        break
                    pty.write(data)
                if pty.fileno() in ready:
                    data = pty.read(pty.in_waiting or 1)
                    if data:
                        conn.sendall(data)
        except OSError:
            pass
        finally:
            self._client = None
            conn.close()
            pty.close()

    def cut(self) -> None:
        """The network drops the connection (the server stays up)."""
        client = self._client
        if client is not None:
            client.shutdown(socket.SHUT_RDWR)

    def close(self) -> None:
        self._stop.set()
        self.cut()
        self._thread.join(timeout=2.0)
        self.server.close()


def _connected(link, timeout=10.0):
    assert link.wait_connected(timeout), link.snapshot()
    return link


# -- the conformance class --------------------------------------------------------------------------
class LinkConformance:
    """What the link needs of every back-end; a subclass provides a class-scoped ``link`` fixture."""

    timeout = 10.0

    def test_handshake(self, link):
        snap = link.snapshot()
        assert snap.connected and snap.last_error == ""
        assert snap.board_info["firmware"] == sp.FIRMWARE_NAME
        assert (snap.board_info["protocol"], snap.board_info["axes"]) == (sp.PROTOCOL_VERSION, sp.AXES)

    def test_ping(self, link):
        assert 0 < link.ping() < 1.0
        assert link.snapshot().latency.last > 0

    def test_target_is_reached_and_acknowledged(self, link):
        link.set_target([120, -80, 40])
        wait_until(lambda: link.snapshot().target_acked, self.timeout, "the target acknowledged")
        wait_until(lambda: link.status().positions == (120, -80, 40), self.timeout, "the axes at the target")
        assert link.snapshot().clamped == [False] * 3

    def test_reports_carry_the_distance(self, link):
        link.subscribe(20)
        first = link.snapshot().counters["reports"]
        wait_until(lambda: link.snapshot().counters["reports"] >= first + 3, self.timeout, "three reports")
        # the default world: a plate 0.45 m above the base, in range of the arm's sensor
        wait_until(lambda: link.snapshot().latest_report.distance_mm > 0, self.timeout, "a distance in range")

    def test_snapshot_is_immutable(self, link):
        snap = link.snapshot()
        with pytest.raises(dataclasses.FrozenInstanceError):
            snap.state = "closed"
        with pytest.raises(TypeError):
            snap.counters["sent"] = 0
        sent = snap.counters["sent"]
        link.ping()
        assert snap.counters["sent"] == sent < link.snapshot().counters["sent"]


def _close_all(*things):
    for t in things:
        t.close() if hasattr(t, "close") else t.stop()


class TestMockURL(LinkConformance):
    @pytest.fixture(scope="class")
    @classmethod
    def link(cls):
        link = _connected(backends.open_link("mock://conformance"))
        assert isinstance(link.board, MockBoard)
        yield link
        link.close()
        assert link.board.path is None            # the board the back-end started is stopped with the link


class TestPortPath(LinkConformance):
    @pytest.fixture(scope="class")
    @classmethod
    def link(cls):
        board = MockBoard().start()
        link = backends.open_link(board.path)      # a bare path: a port that resets when opened
        assert link.wait_banner
        yield _connected(link)
        _close_all(link, board)


class TestSocketURL(LinkConformance):
    @pytest.fixture(scope="class")
    @classmethod
    def bridge(cls):
        board = MockBoard().start()
        bridge = TcpBridge(board)
        yield bridge
        _close_all(bridge, board)

    @pytest.fixture(scope="class")
    @classmethod
    def link(cls, bridge):
        link = backends.open_link(bridge.url)
        assert not link.wait_banner                # over the network nothing resets
        yield _connected(link)
        link.close()

    def test_the_network_drops_and_the_link_reconnects(self, link, bridge):
        link.set_target([10, 20, 30])
        wait_until(lambda: link.snapshot().target_acked, what="the first target")
        wait_until(lambda: link.health().rest_positions == (10, 20, 30), what="the board acknowledged at rest")
        bridge.cut()
        wait_until(lambda: bridge.connections >= 2 and link.snapshot().connected, what="reconnected over TCP")
        assert link.snapshot().counters["reconnects"] >= 1
        # the bridge opened the board's port again, which resets it (as an Uno): the link restored its positions
        wait_until(lambda: link.status().positions == (10, 20, 30), what="the target still held")
        assert link.snapshot().counters["restores"] >= 1 and bridge.board.physical_positions == [10, 20, 30]


def _open_plugin_board(url: str) -> Endpoint:
    board = MockBoard().start()
    return Endpoint(lambda: board.path, board=board, close=board.stop)


class TestPluginScheme(LinkConformance):
    """A scheme a plugin registers is opened through its back-end."""

    @pytest.fixture(scope="class")
    @classmethod
    def link(cls):
        calls = []

        def opener(url):
            calls.append(url)
            return _open_plugin_board(url)
        backends.register_backend("plugboard", opener, doc="a test plug-in")
        try:
            link = _connected(backends.open_link("plugboard://left"))
            assert calls == ["plugboard://left"] and isinstance(link.board, MockBoard)
            yield link
            link.close()
        finally:
            backends.unregister_backend("plugboard")


@pytest.mark.slow
@pytest.mark.emulator
class TestSimURL(LinkConformance):
    timeout = 20.0

    @pytest.fixture(scope="class")
    @classmethod
    def link(cls):
        why = backends.missing("sim://")
        if why:
            pytest.skip(f"emulated board unavailable: {why}")
        link = backends.open_link("sim://")
        yield _connected(link, 20.0)
        link.close()


# -- loop:// ----------------------------------------------------------------------------------------
def test_loop_url_reaches_pyserial_and_no_board_answers():
    link = backends.open_link("loop://", handshake_timeout=0.2)
    try:
        # the loop echoes the handshake back: a command is no board line, so it is counted and dropped
        wait_until(lambda: link.snapshot().counters["malformed"] >= 1, what="the echoed H counted as malformed")
        wait_until(lambda: "no answer to the handshake" in link.snapshot().last_error, what="the handshake failing")
        assert not link.snapshot().connected and link.board is None
    finally:
        link.close()


# -- the registry -----------------------------------------------------------------------------------
@pytest.mark.parametrize("device, url, scheme", [
    ("mock", "mock://", "mock"),
    ("mock:arm", "mock://arm", "mock"),
    ("mock://arm", "mock://arm", "mock"),
    ("sim", "sim://", "sim"),
    ("sim://", "sim://", "sim"),
    ("/dev/ttyACM0", "/dev/ttyACM0", ""),
    ("COM3", "COM3", ""),
    ("socket://10.0.0.7:7000", "socket://10.0.0.7:7000", "socket"),
    ("RFC2217://host:2217", "RFC2217://host:2217", "rfc2217"),
    ("loop://", "loop://", "loop"),
])
def test_devices_and_their_schemes(device, url, scheme):
    assert backends.canonical_device(device) == url
    assert backends.scheme_of(device) == scheme


def test_the_schemes_are_found_in_their_places():
    assert backends.find_backend("mock").open.__name__ == "_open_mock"
    assert backends.find_backend(backends.PORT).open.__name__ == "_open_port_path"
    sim = backends.find_backend("sim")                     # the installed entry point
    assert sim.open.__module__ == "flowgraph_firmware.sim.backend"
    for scheme in ("socket", "rfc2217", "loop"):           # pyserial's handlers
        assert "pyserial" in backends.find_backend(scheme).doc
    assert {"mock", "sim", "socket", "rfc2217", "loop"} <= set(backends.known_schemes())


def test_an_unknown_scheme_lists_the_known_ones():
    with pytest.raises(UnknownScheme) as info:
        backends.open_link("usb://board")
    msg = str(info.value)
    assert "device 'usb://board'" in msg and "'usb://'" in msg
    for known in ("mock://", "sim://", "socket://", "loop://", "rfc2217://", "port path"):
        assert known in msg
    assert backends.missing("usb://board") == msg


def test_a_pyserial_handler_that_fails_to_import_is_not_an_unknown_protocol():
    try:
        import hid  # noqa: F401
        pytest.skip("hid is installed here: cp2110:// imports")
    except ImportError:
        pass
    with pytest.raises(BackendError) as info:
        backends.open_link("cp2110://0001:0002")
    assert not isinstance(info.value, UnknownScheme)
    assert "failed to import" in str(info.value) and "hid" in str(info.value)
    assert isinstance(info.value.__cause__, ImportError)


def test_registering_a_taken_scheme_needs_replace():
    with pytest.raises(ValueError, match="already registered"):
        backends.register_backend("mock", _open_plugin_board)
    try:
        backends.register_backend("twice", _open_plugin_board)
        replaced = backends.register_backend("twice", Backend("twice", _open_plugin_board, doc="new"), replace=True)
        assert backends.find_backend("TWICE") is replaced
    finally:
        backends.unregister_backend("twice")


PLUGIN = '''
from flowgraph_nodes.live.backends import Backend, Endpoint
from flowgraph_nodes.live.mockboard import MockBoard

def _open(url):
    board = MockBoard().start()
    return Endpoint(lambda: board.path, board=board, close=board.stop)

BACKEND = Backend("viaep", _open, missing=lambda: None, doc="declared by an entry point")
'''


def test_an_entry_point_backend_is_loaded_when_its_scheme_is_first_opened(tmp_path, monkeypatch):
    (tmp_path / "fg_plugin_viaep.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    eps = [metadata.EntryPoint(name="viaep", value="fg_plugin_viaep:BACKEND", group=backends.ENTRY_POINT_GROUP),
           metadata.EntryPoint(name="broken", value="fg_no_such_plugin:BACKEND", group=backends.ENTRY_POINT_GROUP)]
    monkeypatch.setattr(backends, "_entry_points", lambda: eps)
    try:
        assert {"viaep", "broken"} <= set(backends.known_schemes())
        assert "fg_plugin_viaep" not in sys.modules                  # listed, not imported
        link = _connected(backends.open_link("viaep://one"))
        try:
            assert "fg_plugin_viaep" in sys.modules and link.call("P").ok
        finally:
            link.close()
        with pytest.raises(BackendError) as info:                    # a plugin that fails to import says so
            backends.open_link("broken://x")
        assert not isinstance(info.value, UnknownScheme)
        assert "fg_no_such_plugin" in str(info.value) and isinstance(info.value.__cause__, ImportError)
    finally:
        backends.unregister_backend("viaep")
        sys.modules.pop("fg_plugin_viaep", None)


def test_bad_link_options_stop_the_board_started_for_them():
    started = []

    def opener(url):
        endpoint = _open_plugin_board(url)
        started.append(endpoint.board)
        return endpoint
    backends.register_backend("badopts", opener)
    try:
        with pytest.raises(TypeError):
            backends.open_link("badopts://", no_such_option=1)
        assert started and started[0].path is None
    finally:
        backends.unregister_backend("badopts")


def test_the_live_package_never_imports_the_firmware_package():
    """sim:// is found through its entry point only: live knows no emulator by name."""
    for path in sorted((ROOT / "nodes" / "live").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            assert not any(n.startswith(("flowgraph_firmware", "firmware")) for n in names), path.name


def test_the_unknown_scheme_error_survives_pickling():
    import pickle
    err = UnknownScheme("usb://1", "usb", ["mock"])
    back = pickle.loads(pickle.dumps(err))
    assert str(back) == str(err) and back.known == ("mock",)
