"""The host side of the serial protocol: a :class:`Link` is one connection to one board.

A link opens its port with pyserial (``serial.serial_for_url``, at whatever URL or path its
``locate`` callable names at each (re)connect: the back-ends of :mod:`.backends` supply it), and
runs a background thread that handshakes, reads and splits lines, dispatches replies (by sequence
number), reports, status lines and events, retries, keeps the board's watchdog fed, and
reconnects after the port vanishes.  Writes happen on the caller's thread (no wake-up delay)
under the link's lock.  Readers outside the link see it through :meth:`Link.snapshot`, one
immutable :class:`~flowgraph_nodes.live.snapshot.LinkSnapshot` taken under that lock.

- **Flow control**: grbl's character counting: the bytes of commands sent but not yet answered
  never exceed the board's 64-byte receive buffer (``flow="count"``), or one command in flight
  (``flow="single"``).  The immediate characters ``?`` and ``!`` are not counted.
- **Retries**: ``err <seq> 1`` (checksum) or no answer within ``ack_timeout`` resends the command
  with a new sequence number, up to ``retries`` times.
- **Targets**: :meth:`Link.set_target` keeps only the latest; it is written when the flow
  control allows, so a link slower than the tick coalesces targets (latest wins).  After a
  reconnect or a watchdog event the latest target is sent again.
- **Connecting** (:meth:`Link._connect`, in named steps): open the port, wait for the banner if the
  board resets when opened (a real Uno), send ``H`` and wait for its answer, check the protocol
  version and the axes, then start the session (watchdog, report subscription, latest target).
- **Reconnect**: a serial exception (port gone) sets the state to ``disconnected``; the thread
  retries opening with a backoff (50 ms doubling to 1 s), handshakes, re-subscribes reports,
  re-sends the watchdog timeout and the latest target, and the state is ``connected`` again.
  A protocol version mismatch is final: state ``error`` and :class:`VersionMismatch`.

Which device to open is :mod:`.backends`' business (``mock://``, ``sim://``, ports, pyserial
URLs); sharing one link between the nodes of a process is :mod:`.sharing`'s.  What stands alone
lives beside this module: the send window (:mod:`.flow`), line framing
(:class:`~flowgraph_nodes.live.protocol.LineSplitter`) and the snapshot (:mod:`.snapshot`).  The
rest stays together, one class: the thread, the connection steps and the dispatch of the board's
lines share one lock and one state, and splitting them would only spread that state over files.
"""
from __future__ import annotations

import collections
import threading
import time
from types import MappingProxyType
from typing import Any, Callable, Sequence

from . import protocol as sp
from .errors import LinkError, VersionMismatch
from .flow import Pending, SendWindow, check_flow
from .snapshot import COUNTERS, LatencyStats, LinkSnapshot, latency_stats

__all__ = ["Link", "LinkError", "VersionMismatch", "Pending", "LINK_OPTIONS", "await_handshake"]

#: the options a link can be asked for (and re-configured with, see :meth:`Link.configure`)
LINK_OPTIONS = ("baudrate", "flow", "ack_timeout", "retries", "wait_banner", "banner_timeout", "handshake_timeout",
                "keepalive", "read_timeout", "write_timeout")


class Link:
    """One connection to one board (see the module docstring).

    Parameters
    ----------
    locate
        A callable returning the pyserial URL or path to open now (raising or returning None
        when the port is absent), called at every (re)connect; or a fixed string.
    name
        For messages (the device string).
    board
        The handle of a board a back-end started for this link (a mock board, the emulator), for tests.
    on_close
        Called once by :meth:`close`, after the port is closed (stops what a back-end started).
    baudrate, flow, ack_timeout, retries
        Port speed; flow control (``"count"`` or ``"single"``); resend a command not answered within
        ``ack_timeout`` seconds, at most ``retries`` times.
    wait_banner
        Wait up to ``banner_timeout`` for the banner after opening (a real Uno resets when the
        port opens and its bootloader eats bytes for ~1.6 s) before sending ``H``.
    report_ms, watchdog_ms
        Report subscription (0: none) and watchdog timeout sent after every handshake.
    keepalive
        Send a ping when the host has written nothing for a quarter of the watchdog timeout.
    """

    def __init__(self, locate: Callable[[], str | None] | str, *, name: str = "", board: Any = None,
                 on_close: Callable[[], None] | None = None, baudrate: int = sp.BAUDRATE, flow: str = "count",
                 ack_timeout: float = 0.25, retries: int = 5, wait_banner: bool = False, banner_timeout: float = 2.5,
                 handshake_timeout: float = 2.0, report_ms: int = 0, watchdog_ms: int = 1000, keepalive: bool = True,
                 read_timeout: float = 0.002, write_timeout: float = 0.5):
        self._locate = locate if callable(locate) else (lambda: locate)
        self.name = name or (locate if isinstance(locate, str) else "link")
        self._window = SendWindow(check_flow(flow))
        self.baudrate = baudrate
        self.ack_timeout, self.retries = ack_timeout, retries
        self.wait_banner, self.banner_timeout, self.handshake_timeout = wait_banner, banner_timeout, handshake_timeout
        self.report_ms, self.watchdog_ms, self.keepalive = report_ms, watchdog_ms, keepalive
        self.read_timeout, self.write_timeout = read_timeout, write_timeout
        self.board: Any = board
        self._on_close = on_close
        self.lock = threading.RLock()
        # the state below changes under the lock; readers outside the link use snapshot()
        self.state = "connecting"
        self.fatal: BaseException | None = None
        self.last_error = ""
        self.board_info: dict[str, Any] = {}
        self.banner: sp.Banner | None = None
        self.counters = dict.fromkeys(COUNTERS, 0)
        self.latencies: collections.deque[float] = collections.deque(maxlen=1000)
        self.latest_report: sp.Report | None = None
        self.latest_report_time: float | None = None      # host time.time() of receipt
        self.latest_report_mono: float | None = None
        self.latest_status: sp.Status | None = None
        self.events: collections.deque[tuple[float, str]] = collections.deque(maxlen=100)
        self.target: tuple[int, ...] | None = None          # the latest wanted target
        self.acked_target: tuple[int, ...] | None = None    # the last target the board accepted
        self.clamp_mask = 0
        self.target_refused = ""
        self._target_dirty = False
        self._port: Any = None
        self._lines = sp.LineSplitter()
        self._last_write = 0.0
        self._status_waiters: list[threading.Event] = []
        self._connected = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._listeners: list[Callable[[Any], None]] = []
        self._connected_once = False

    # -- life cycle -------------------------------------------------------------------------------
    def start(self) -> "Link":
        """Start the background thread (it connects and keeps connecting); returns self."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=f"link-{self.name}", daemon=True)
            self._thread.start()
        return self

    def wait_connected(self, timeout: float = 5.0) -> bool:
        """Wait until connected; True if so.  Raises the fatal error (e.g. :class:`VersionMismatch`)."""
        deadline = time.monotonic() + timeout
        while True:
            if self.fatal is not None:
                raise self.fatal
            if self._connected.is_set():
                return True
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self._connected.wait(min(left, 0.05))

    def close(self) -> None:
        """Stop the thread, close the port and whatever the link's back-end started (mock board, emulator)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=3.0)
        self._thread = None
        with self.lock:
            self._drop_port("closed")
            self.state = "closed"
        closer, self._on_close = self._on_close, None
        if closer is not None:
            try:
                closer()
            except Exception:  # best effort: a dead emulator must not stop the caller from closing
                pass

    def __enter__(self) -> "Link":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def configure(self, **options: Any) -> None:
        """Change link options (names in :data:`LINK_OPTIONS`) on a running link.

        Port settings (``baudrate``, ``read_timeout``, ``write_timeout``) apply to the open port
        at once; ``wait_banner`` and the handshake timeouts from the next (re)connect.

        Raises
        ------
        TypeError
            For a name that is not a link option.
        ValueError
            For a ``flow`` other than ``"count"`` or ``"single"``.
        """
        unknown = sorted(set(options) - set(LINK_OPTIONS))
        if unknown:
            raise TypeError(f"not link options: {', '.join(unknown)} (options: {', '.join(LINK_OPTIONS)})")
        if "flow" in options:
            check_flow(options["flow"])     # before any option changes
        with self.lock:
            for key, value in options.items():
                setattr(self, key, value)
            if self._port is not None:
                self._apply_port_settings(self._port)

    @property
    def flow(self) -> str:
        """``"count"`` (grbl's character counting) or ``"single"`` (one command in flight)."""
        return self._window.flow

    @flow.setter
    def flow(self, flow: str) -> None:
        self._window.flow = check_flow(flow)

    @property
    def peak_budget(self) -> int:
        """The most bytes ever unacknowledged (at most 64 with ``flow="count"``)."""
        return self._window.peak

    @property
    def options(self) -> dict[str, Any]:
        """The link options in force, by name (:data:`LINK_OPTIONS`)."""
        with self.lock:
            return {key: getattr(self, key) for key in LINK_OPTIONS}

    # -- commands ---------------------------------------------------------------------------------
    def request(self, letter: str, *args: int) -> Pending:
        """Send a command without waiting; the :class:`Pending` tells its fate.

        Raises
        ------
        LinkError
            If the link is not connected.
        """
        with self.lock:
            if self.state != "connected":
                raise LinkError(f"{self.name}: not connected ({self.state}{': ' + self.last_error if self.last_error else ''})")
            p = Pending(letter, tuple(int(a) for a in args))
            self._submit(p)
            return p

    def call(self, letter: str, *args: int, timeout: float = 2.0) -> sp.Reply:
        """Send a command and wait for its reply (retries included)."""
        return self.request(letter, *args).wait(timeout)

    def ping(self, timeout: float = 2.0) -> float:
        """Round-trip time of one ``P`` (seconds)."""
        p = self.request("P")
        p.wait(timeout)
        return p.rtt if p.rtt is not None else float("nan")

    def set_target(self, steps: Sequence[int]) -> None:
        """Make ``steps`` the latest target; it is sent as soon as the flow control allows."""
        target = tuple(int(s) for s in steps)
        if len(target) != sp.AXES:
            raise ValueError(f"a target needs {sp.AXES} step counts, got {len(target)}")
        with self.lock:
            self.target = target
            self._target_dirty = True
            if self.state == "connected":
                self._pump()

    @property
    def target_acked(self) -> bool:
        return self.target is not None and self.acked_target == self.target

    def status(self, timeout: float = 1.0) -> sp.Status:
        """Send ``?`` and wait for the status line."""
        ev = threading.Event()
        with self.lock:
            before = self.latest_status
            self._status_waiters.append(ev)
            self._write_raw(b"?")
        if not ev.wait(timeout) or self.latest_status is before:
            raise LinkError(f"{self.name}: no status line within {timeout} s")
        assert self.latest_status is not None
        return self.latest_status

    def estop(self) -> None:
        """Send the immediate emergency stop ``!`` (latched on the board until ``X``)."""
        with self.lock:
            self._write_raw(b"!")

    def subscribe(self, period_ms: int) -> None:
        """Subscribe to reports every ``period_ms`` (0: off); kept across reconnects."""
        with self.lock:
            self.report_ms = int(period_ms)
            if self.state == "connected":
                self._submit(Pending("R", (self.report_ms,), internal=True))

    def set_watchdog(self, timeout_ms: int) -> None:
        """Set the board's watchdog timeout (0: off); kept across reconnects."""
        with self.lock:
            self.watchdog_ms = int(timeout_ms)
            if self.state == "connected":
                self._submit(Pending("W", (self.watchdog_ms,), internal=True))

    def add_listener(self, fn: Callable[[Any], None]) -> None:
        """Call ``fn(message)`` from the reader thread for every report, status and event."""
        self._listeners.append(fn)

    def latency(self) -> dict[str, float]:
        """Last, median and p99 of the acknowledgement round trips so far (seconds)."""
        with self.lock:
            return latency_stats(list(self.latencies))

    def snapshot(self) -> LinkSnapshot:
        """Everything a reader may want of the link, consistent and immutable (taken under the lock)."""
        with self.lock:
            return LinkSnapshot(
                name=self.name, state=self.state, last_error=self.last_error, fatal=self.fatal,
                board_info=_frozen(self.board_info), banner=self.banner, counters=_frozen(self.counters),
                latency=LatencyStats.of(list(self.latencies)), in_flight=len(self._window.in_flight),
                peak_budget=self._window.peak, latest_report=self.latest_report,
                report_time=self.latest_report_time, report_monotonic=self.latest_report_mono,
                latest_status=self.latest_status, target=self.target, acked_target=self.acked_target,
                clamp_mask=self.clamp_mask, target_refused=self.target_refused, report_ms=self.report_ms,
                watchdog_ms=self.watchdog_ms)

    # -- sending (under the lock) -----------------------------------------------------------------
    def _submit(self, p: Pending) -> None:
        self._window.queue.append(p)
        self._pump()

    def _pump(self) -> None:
        """Write queued commands, then the latest target, while the flow control allows."""
        if self._port is None:
            return
        window = self._window
        while window.queue:
            p = window.queue[0]
            framed = window.frame(p.letter, p.args)
            if framed is None:
                return
            window.queue.popleft()
            self._write_cmd(p, *framed)
        if self._target_dirty and self.target is not None and self.state == "connected":
            framed = window.frame("T", self.target)
            if framed is None:
                return
            self._target_dirty = False
            self._write_cmd(Pending("T", self.target, internal=True), *framed)

    def _write_cmd(self, p: Pending, seq: int, data: bytes) -> None:
        self._window.mark_sent(p, seq, data, time.perf_counter())
        self.counters["sent"] += 1
        self._write_raw(data)

    def _write_raw(self, data: bytes) -> None:
        if self._port is None:
            raise LinkError(f"{self.name}: not connected ({self.state})")
        try:
            self._port.write(data)
            self._last_write = time.monotonic()
        except Exception as exc:   # SerialException, OSError, write timeout: the port is gone
            self._drop_port(f"write failed: {exc}")

    def _retry(self, p: Pending, why: str) -> None:
        """Resend ``p`` with a new seq (a T only if it is still the latest target)."""
        if p.letter == "T" and p.internal:
            if p.args == self.target and not any(q.letter == "T" and q.args == self.target
                                                  for q in self._window.in_flight.values()):
                self.counters["retries"] += 1
                self._target_dirty = True
            return
        if p.attempts > self.retries:
            self.counters["failed"] += 1
            p.finish(error=LinkError(f"{self.name}: {p.letter} failed after {p.attempts} attempts ({why})"))
            return
        self.counters["retries"] += 1
        self._window.queue.appendleft(p)

    # -- the thread ------------------------------------------------------------------------------
    def _run(self) -> None:
        backoff = 0.05
        while not self._stop.is_set():
            if self._port is None:
                try:
                    self._connect()
                    backoff = 0.05
                except VersionMismatch as exc:
                    with self.lock:
                        self.fatal = exc
                        self.last_error = str(exc)
                        self._drop_port(str(exc))
                        self.state = "error"
                    return
                except Exception as exc:   # port absent, open failed, no answer: try again later
                    with self.lock:
                        self._drop_port(f"{type(exc).__name__}: {exc}")
                        self.last_error = f"{type(exc).__name__}: {exc}"
                    self._stop.wait(backoff)
                    backoff = min(backoff * 2, 1.0)
                continue
            try:
                self._read_once()
                with self.lock:
                    self._check_timeouts()
                    self._keep_alive()
            except Exception as exc:   # SerialException / OSError: the port vanished
                with self.lock:
                    self._drop_port(f"{type(exc).__name__}: {exc}")

    # -- connecting, step by step -----------------------------------------------------------------
    def _connect(self) -> None:
        """Open, (banner), handshake, check the board, start the session; raises to retry later."""
        self._open_port()
        if self.wait_banner:
            self._await_banner(self.banner_timeout, fresh=True)
        reply = self._handshake()
        self._start_session(self._board_info(reply))

    def _open_port(self) -> None:
        import serial   # pyserial
        url = self._locate()
        if not url:
            raise serial.SerialException(f"{self.name}: port not present")
        port = serial.serial_for_url(url, baudrate=self.baudrate, timeout=self.read_timeout,
                                     write_timeout=self.write_timeout)
        with self.lock:
            self._port = port
            self._lines.clear()
            self.state = "connecting"

    def _apply_port_settings(self, port: Any) -> None:
        """Give an open pyserial port the link's speed and timeouts (only those that differ)."""
        try:
            for attr, value in (("baudrate", self.baudrate), ("timeout", self.read_timeout),
                                ("write_timeout", self.write_timeout)):
                if getattr(port, attr) != value:
                    setattr(port, attr, value)
        except Exception as exc:   # a port that refuses the setting is as good as gone: reconnect with it
            self._drop_port(f"could not apply the port settings: {exc}")

    def _await_banner(self, timeout: float, fresh: bool = False) -> None:
        """Read until the board's banner arrives (``fresh``: a new one) or ``timeout`` passes."""
        if fresh:
            self.banner = None
        deadline = time.monotonic() + timeout
        while self.banner is None and time.monotonic() < deadline and self._port is not None:
            self._read_once()

    def _handshake(self) -> sp.Reply:
        """Send ``H <version>`` and wait for its answer (retried on timeouts like any command)."""
        with self.lock:
            h = Pending("H", (sp.PROTOCOL_VERSION,), internal=True)
            self._submit(h)
        deadline = time.monotonic() + self.handshake_timeout
        while not h.done.is_set():
            if time.monotonic() > deadline or self._stop.is_set():
                raise LinkError(f"{self.name}: no answer to the handshake within {self.handshake_timeout} s")
            self._read_once()
            with self.lock:
                self._check_timeouts()
            if self._port is None:
                raise LinkError(f"{self.name}: port lost during the handshake")
        if h.error is not None:
            raise h.error
        assert h.reply is not None
        return h.reply

    def _board_info(self, reply: sp.Reply) -> dict[str, Any]:
        """The board's answer to ``H`` as firmware, version, protocol and axes; refuses another protocol."""
        if not reply.ok:
            if reply.code == sp.ERR_VERSION:
                self._await_banner(min(self.banner_timeout, 0.5))      # the banner names the board's version
                b = self.banner
                theirs = (f"the board ({b.firmware} {b.version}) speaks protocol version {b.protocol}" if b
                          else "the board speaks another protocol version")
                raise VersionMismatch(f"{self.name}: protocol version mismatch: this host speaks protocol version "
                                      f"{sp.PROTOCOL_VERSION}, {theirs}; refusing to continue (update the firmware "
                                      f"or the host)")
            raise LinkError(f"{self.name}: handshake refused: err {reply.code} ({reply.message})")
        vals = reply.values
        try:
            name, version, proto, axes = vals[0], vals[1], int(vals[2]), int(vals[3])
        except (IndexError, ValueError):
            raise LinkError(f"{self.name}: malformed handshake reply {vals!r}") from None
        if proto != sp.PROTOCOL_VERSION:
            raise VersionMismatch(f"{self.name}: protocol version mismatch: this host speaks protocol version "
                                  f"{sp.PROTOCOL_VERSION}, the board ({name} {version}) speaks {proto}; refusing to continue")
        if axes != sp.AXES:
            raise VersionMismatch(f"{self.name}: the board has {axes} axes, this host drives {sp.AXES}")
        return {"firmware": name, "version": version, "protocol": proto, "axes": axes}

    def _start_session(self, board_info: dict[str, Any]) -> None:
        """Connected: send the watchdog timeout, the report subscription and the latest target."""
        with self.lock:
            self.board_info = board_info
            if self._connected_once:
                self.counters["reconnects"] += 1
            self._connected_once = True
            self.state = "connected"
            self.last_error = ""
            self._submit(Pending("W", (self.watchdog_ms,), internal=True))
            if self.report_ms:
                self._submit(Pending("R", (self.report_ms,), internal=True))
            if self.target is not None:
                self._target_dirty = True
            self._pump()
            self._connected.set()

    def _drop_port(self, why: str) -> None:
        """Close the port (if any), fail what was in flight, state ``disconnected``."""
        port, self._port = self._port, None
        self._connected.clear()
        if port is not None:
            try:
                port.close()
            except Exception:  # closing a vanished port may fail too; it is gone either way
                pass
            if self.state not in ("error", "closed"):
                self.state = "disconnected"
            self.last_error = why
        for p in self._window.drain():
            if not p.internal:
                p.finish(error=LinkError(f"{self.name}: disconnected ({why})"))

    # -- reading and dispatching ------------------------------------------------------------------
    def _read_once(self) -> None:
        port = self._port
        if port is None:
            return
        data = port.read(1)
        if data:
            n = port.in_waiting
            if n:
                data += port.read(n)
        if not data:
            return
        overflows = self._lines.overflows
        for line in self._lines.feed(data):
            self._line(line)
        if self._lines.overflows != overflows:
            with self.lock:
                self.counters["malformed"] += 1

    def _line(self, line: bytes) -> None:
        now = time.perf_counter()
        with self.lock:
            try:
                msg = sp.parse_line(line)
            except sp.ChecksumError:
                self.counters["checksum_errors"] += 1
                return
            except sp.ProtocolError:
                self.counters["malformed"] += 1
                return
            if isinstance(msg, sp.Reply):
                self._reply(msg, now)
            elif isinstance(msg, sp.Report):
                self.latest_report = msg
                self.latest_report_time = time.time()
                self.latest_report_mono = time.monotonic()
                self.counters["reports"] += 1
            elif isinstance(msg, sp.Status):
                self.latest_status = msg
                waiters, self._status_waiters = self._status_waiters, []
                for ev in waiters:
                    ev.set()
            elif isinstance(msg, sp.Event):
                self._event(msg)
            elif isinstance(msg, sp.Banner):
                self.banner = msg
        for fn in self._listeners:
            try:
                fn(msg)
            except Exception:  # a listener's bug must not kill the reader thread
                pass

    def _event(self, msg: sp.Event) -> None:
        self.counters["events"] += 1
        if msg.name in ("watchdog", "estop"):
            self.counters[msg.name] += 1
        self.events.append((time.time(), msg.name))
        if msg.name == "watchdog" and self.target is not None and self.state == "connected":
            self._target_dirty = True      # resume: the board held where it stopped
            self._pump()

    def _reply(self, r: sp.Reply, now: float) -> None:
        if r.seq is None:                   # "err - 1": the board could not read the seq
            self.counters["board_checksum_errors"] += 1
            return
        p = self._window.answered(r.seq)
        if p is None:                       # a late answer to a command already timed out
            return
        if r.ok:
            self._accepted(p, r, now)
        elif r.code == sp.ERR_CHECKSUM:
            self.counters["board_checksum_errors"] += 1
            self._retry(p, "checksum error")
        elif r.code == sp.ERR_NO_HANDSHAKE and p.letter != "H":
            self.counters["errors"] += 1
            p.finish(reply=r)
            self._drop_port("the board lost the handshake (reset?)")
            return
        else:
            self.counters["errors"] += 1
            if p.letter == "T":
                self.target_refused = f"err {r.code}: {r.message}"
            p.finish(reply=r)
        self._pump()

    def _accepted(self, p: Pending, r: sp.Reply, now: float) -> None:
        self.counters["acked"] += 1
        p.rtt = now - p.sent_at
        self.latencies.append(p.rtt)
        if p.letter == "T":
            self.acked_target = p.args
            try:
                self.clamp_mask = int(r.values[0]) if r.values else 0
            except ValueError:
                self.clamp_mask = 0
            if self.clamp_mask:
                self.counters["clamped"] += 1
            self.target_refused = ""
        p.finish(reply=r)

    def _check_timeouts(self) -> None:
        late = self._window.overdue(time.perf_counter(), self.ack_timeout)
        for p in late:
            self.counters["timeouts"] += 1
            self._retry(p, "timeout")
        if late:
            self._pump()

    def _keep_alive(self) -> None:
        if (self.keepalive and self.state == "connected" and self.watchdog_ms > 0 and not self._window.in_flight
                and time.monotonic() - self._last_write > self.watchdog_ms / 4000.0):
            self._submit(Pending("P", (), internal=True))


def _frozen(mapping: dict[str, Any]) -> MappingProxyType[str, Any]:
    return MappingProxyType(dict(mapping))


def await_handshake(link: Link, timeout: float) -> Link:
    """Wait up to ``timeout`` for a link's first handshake, and return it connected or not.

    The nodes call this in setup; a link still not connected (or failed for
    good) is reported from their compute, on the node, not raised here.
    """
    try:
        link.wait_connected(timeout)
    except LinkError:
        pass
    return link
