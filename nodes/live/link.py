"""The host side of the serial protocol: one :class:`Link` per board, shared by the nodes.

A link owns a pyserial port (``serial.serial_for_url``) and a background thread that opens it,
handshakes, reads and splits lines, dispatches replies (by sequence number), reports, status
lines and events, retries, keeps the board's watchdog fed, and reconnects after the port
vanishes.  Writes happen on the caller's thread (no wake-up delay) under the link's lock.

- **Devices**: ``mock`` (or ``mock:NAME`` for separate boards) starts an in-process
  :class:`~flowgraph_nodes.live.mockboard.MockBoard` on a pty; ``sim`` starts the firmware in the emulator via
  ``firmware/sim/fgsim.py``; anything else is a pyserial URL or port path (``/dev/ttyACM0``,
  ``socket://host:port``, ``rfc2217://...``).  The path is resolved again at every (re)connect,
  so a mock board re-plugged at a new pty is found again.
- **Flow control**: grbl's character counting: the bytes of commands sent but not yet answered
  never exceed the board's 64-byte receive buffer (``flow="count"``), or one command in flight
  (``flow="single"``).  The immediate characters ``?`` and ``!`` are not counted.
- **Retries**: ``err <seq> 1`` (checksum) or no answer within ``ack_timeout`` resends the command
  with a new sequence number, up to ``retries`` times.
- **Targets**: :meth:`Link.set_target` keeps only the latest; it is written when the flow
  control allows, so a link slower than the tick coalesces targets (latest wins).  After a
  reconnect or a watchdog event the latest target is sent again.
- **Reconnect**: a serial exception (port gone) sets the state to ``disconnected``; the thread
  retries opening with a backoff (50 ms doubling to 1 s), handshakes, re-subscribes reports,
  re-sends the watchdog timeout and the latest target, and the state is ``connected`` again.
  A protocol version mismatch is final: state ``error`` and :class:`VersionMismatch`.
- **Registry**: :func:`acquire` / :func:`release` share one link per device string in the process
  (``serial.out`` and ``sensor.in`` of one graph use one connection), counted by reference.
"""
from __future__ import annotations

import collections
import statistics
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

from . import protocol as sp

__all__ = ["Link", "LinkError", "VersionMismatch", "Pending", "acquire", "release", "open_link", "latency_stats",
           "sim_missing", "await_handshake"]

STATES = ("connecting", "connected", "disconnected", "error", "closed")


class LinkError(RuntimeError):
    """The link cannot do what was asked (not connected, closed, device unusable)."""


class VersionMismatch(LinkError):
    """The board speaks another protocol version; the host refuses to continue."""


@dataclass
class Pending:
    """A command sent (or to be sent) and its fate: ``wait()`` returns the :class:`~flowgraph_nodes.live.protocol.Reply`."""

    letter: str
    args: tuple[int, ...]
    seq: int = -1
    data: bytes = b""
    sent_at: float = 0.0
    attempts: int = 0
    reply: sp.Reply | None = None
    error: BaseException | None = None
    rtt: float | None = None
    internal: bool = False
    done: threading.Event = field(default_factory=threading.Event)

    def wait(self, timeout: float | None = None) -> sp.Reply:
        """Block until answered (or failed); raises :class:`LinkError` on failure or timeout."""
        if not self.done.wait(timeout):
            raise LinkError(f"no answer to {self.letter} within {timeout} s")
        if self.error is not None:
            raise self.error
        assert self.reply is not None
        return self.reply


def latency_stats(samples: Sequence[float]) -> dict[str, float]:
    """Last, median and 99th percentile of round trips (seconds; nan without samples).

    >>> latency_stats([0.001, 0.002, 0.003])["median"]
    0.002
    """
    if not samples:
        nan = float("nan")
        return {"last": nan, "median": nan, "p99": nan}
    s = sorted(samples)
    return {"last": samples[-1], "median": statistics.median(s), "p99": s[min(len(s) - 1, int(0.99 * len(s)))]}


class Link:
    """One connection to one board (see the module docstring).

    Parameters
    ----------
    resolve
        A callable returning the pyserial URL or path to open now (raising or returning None
        when the port is absent), or a fixed string.
    name
        For messages (the device string).
    wait_banner
        Wait up to ``banner_timeout`` for the banner after opening (a real Uno resets when the
        port opens and its bootloader eats bytes for ~1.6 s) before sending ``H``.
    report_ms, watchdog_ms
        Report subscription (0: none) and watchdog timeout sent after every handshake.
    keepalive
        Send a ping when the host has written nothing for a quarter of the watchdog timeout.
    """

    def __init__(self, resolve: Callable[[], str | None] | str, *, name: str = "", baudrate: int = sp.BAUDRATE,
                 flow: str = "count", ack_timeout: float = 0.25, retries: int = 5, wait_banner: bool = False,
                 banner_timeout: float = 2.5, handshake_timeout: float = 2.0, report_ms: int = 0,
                 watchdog_ms: int = 1000, keepalive: bool = True, read_timeout: float = 0.002,
                 write_timeout: float = 0.5):
        if flow not in ("count", "single"):
            raise ValueError(f"flow must be 'count' or 'single', not {flow!r}")
        self._resolve = resolve if callable(resolve) else (lambda: resolve)
        self.name = name or (resolve if isinstance(resolve, str) else "link")
        self.baudrate, self.flow = baudrate, flow
        self.ack_timeout, self.retries = ack_timeout, retries
        self.wait_banner, self.banner_timeout, self.handshake_timeout = wait_banner, banner_timeout, handshake_timeout
        self.report_ms, self.watchdog_ms, self.keepalive = report_ms, watchdog_ms, keepalive
        self.read_timeout, self.write_timeout = read_timeout, write_timeout
        self.board: Any = None            # the MockBoard (device 'mock') or the emulator handle ('sim')
        self._owned: list[Callable[[], None]] = []   # closers of what this link started
        self.lock = threading.RLock()
        self.state = "connecting"
        self.fatal: BaseException | None = None
        self.last_error = ""
        self.board_info: dict[str, Any] = {}
        self.banner: sp.Banner | None = None
        self.counters = {"sent": 0, "acked": 0, "errors": 0, "retries": 0, "timeouts": 0, "failed": 0,
                         "checksum_errors": 0, "malformed": 0, "reconnects": 0, "reports": 0, "events": 0,
                         "watchdog": 0, "estop": 0, "clamped": 0, "board_checksum_errors": 0}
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
        self._rx = bytearray()
        self._seq = 0
        self._inflight: dict[int, Pending] = {}
        self._queue: collections.deque[Pending] = collections.deque()
        self._budget = 0
        self._last_write = 0.0
        self._status_waiters: list[threading.Event] = []
        self._connected = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._listeners: list[Callable[[Any], None]] = []
        self.refcount = 0
        self._connected_once = False
        self.peak_budget = 0        # most bytes ever unacknowledged (<= 64 with flow="count")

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
        """Stop the thread, close the port and whatever the link started (mock board, emulator)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=3.0)
        self._thread = None
        with self.lock:
            self._drop_port("closed")
            self.state = "closed"
        for closer in reversed(self._owned):
            try:
                closer()
            except Exception:  # best effort: a dead emulator must not stop the others from closing
                pass
        self._owned.clear()

    def __enter__(self) -> "Link":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()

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

    def snapshot(self) -> dict[str, Any]:
        """Counters, state and latency as one JSON-ready dict."""
        with self.lock:
            d: dict[str, Any] = dict(self.counters)
            d["state"] = self.state
            d["in_flight"] = len(self._inflight)
        d.update({f"latency_{k}_ms": v * 1e3 for k, v in self.latency().items()})
        return d

    # -- sending (under the lock) -----------------------------------------------------------------
    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) % sp.SEQ_MOD
        while self._seq in self._inflight:
            self._seq = (self._seq + 1) % sp.SEQ_MOD
        return self._seq

    def _fits(self, n: int) -> bool:
        if self.flow == "single":
            return not self._inflight
        return self._budget + n <= sp.RX_BUFFER

    def _submit(self, p: Pending) -> None:
        self._queue.append(p)
        self._pump()

    def _pump(self) -> None:
        """Write queued commands, then the latest target, while the flow control allows."""
        if self._port is None:
            return
        while self._queue:
            p = self._queue[0]
            seq = self._next_seq()
            data = sp.command(seq, p.letter, *p.args)
            if not self._fits(len(data)):
                self._seq = (self._seq - 1) % sp.SEQ_MOD
                return
            self._queue.popleft()
            self._write_cmd(p, seq, data)
        if self._target_dirty and self.target is not None and self.state == "connected":
            seq = self._next_seq()
            data = sp.command(seq, "T", *self.target)
            if not self._fits(len(data)):
                self._seq = (self._seq - 1) % sp.SEQ_MOD
                return
            self._target_dirty = False
            self._write_cmd(Pending("T", self.target, internal=True), seq, data)

    def _write_cmd(self, p: Pending, seq: int, data: bytes) -> None:
        p.seq, p.data, p.attempts = seq, data, p.attempts + 1
        p.sent_at = time.perf_counter()
        self._inflight[seq] = p
        self._budget += len(data)
        self.peak_budget = max(self.peak_budget, self._budget)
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
                                                  for q in self._inflight.values()):
                self.counters["retries"] += 1
                self._target_dirty = True
            return
        if p.attempts > self.retries:
            self.counters["failed"] += 1
            self._finish(p, error=LinkError(f"{self.name}: {p.letter} failed after {p.attempts} attempts ({why})"))
            return
        self.counters["retries"] += 1
        self._queue.appendleft(p)

    def _finish(self, p: Pending, reply: sp.Reply | None = None, error: BaseException | None = None) -> None:
        p.reply, p.error = reply, error
        p.done.set()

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

    def _open(self) -> Any:
        import serial   # pyserial
        url = self._resolve()
        if not url:
            raise serial.SerialException(f"{self.name}: port not present")
        return serial.serial_for_url(url, baudrate=self.baudrate, timeout=self.read_timeout,
                                     write_timeout=self.write_timeout)

    def _connect(self) -> None:
        port = self._open()
        with self.lock:
            self._port = port
            self._rx.clear()
            self.state = "connecting"
        if self.wait_banner:
            deadline = time.monotonic() + self.banner_timeout
            self.banner = None
            while self.banner is None and time.monotonic() < deadline:
                self._read_once()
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
        reply = h.reply
        assert reply is not None
        if not reply.ok:
            if reply.code == sp.ERR_VERSION:
                deadline = time.monotonic() + min(self.banner_timeout, 0.5)
                while self.banner is None and time.monotonic() < deadline and self._port is not None:
                    self._read_once()      # the banner names the board's version
                theirs = (f"the board ({self.banner.firmware} {self.banner.version}) speaks protocol "
                          f"version {self.banner.protocol}") if self.banner else "the board speaks another protocol version"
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
        with self.lock:
            self.board_info = {"firmware": name, "version": version, "protocol": proto, "axes": axes}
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
        for p in list(self._inflight.values()) + list(self._queue):
            if not p.internal:
                self._finish(p, error=LinkError(f"{self.name}: disconnected ({why})"))
        self._inflight.clear()
        self._queue.clear()
        self._budget = 0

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
        self._rx += data
        while True:
            i = self._rx.find(b"\n")
            if i < 0:
                break
            line = bytes(self._rx[:i])
            del self._rx[:i + 1]
            self._line(line)
        if len(self._rx) > 256:            # no newline in a long time: noise
            self._rx.clear()
            with self.lock:
                self.counters["malformed"] += 1

    def _line(self, line: bytes) -> None:
        line = line.rstrip(b"\r")
        # noise before a line (e.g. the Uno's bootloader or garbage bytes): skip to printable text
        start = 0
        while start < len(line) and not (0x20 < line[start] < 0x7F):
            start += 1
        line = line[start:]
        if not line:
            return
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
                self.counters["events"] += 1
                if msg.name in ("watchdog", "estop"):
                    self.counters[msg.name] += 1
                self.events.append((time.time(), msg.name))
                if msg.name == "watchdog" and self.target is not None and self.state == "connected":
                    self._target_dirty = True      # resume: the board held where it stopped
                    self._pump()
            elif isinstance(msg, sp.Banner):
                self.banner = msg
        for fn in self._listeners:
            try:
                fn(msg)
            except Exception:  # a listener's bug must not kill the reader thread
                pass

    def _reply(self, r: sp.Reply, now: float) -> None:
        if r.seq is None:                   # "err - 1": the board could not read the seq
            self.counters["board_checksum_errors"] += 1
            return
        p = self._inflight.pop(r.seq, None)
        if p is None:                       # a late answer to a command already timed out
            return
        self._budget -= len(p.data)
        if r.ok:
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
            self._finish(p, reply=r)
        elif r.code == sp.ERR_CHECKSUM:
            self.counters["board_checksum_errors"] += 1
            self._retry(p, "checksum error")
        elif r.code == sp.ERR_NO_HANDSHAKE and p.letter != "H":
            self.counters["errors"] += 1
            self._finish(p, reply=r)
            self._drop_port("the board lost the handshake (reset?)")
            return
        else:
            self.counters["errors"] += 1
            if p.letter == "T":
                self.target_refused = f"err {r.code}: {r.message}"
            self._finish(p, reply=r)
        self._pump()

    def _check_timeouts(self) -> None:
        now = time.perf_counter()
        late = [p for p in self._inflight.values() if now - p.sent_at > self.ack_timeout]
        for p in late:
            del self._inflight[p.seq]
            self._budget -= len(p.data)
            self.counters["timeouts"] += 1
            self._retry(p, "timeout")
        if late:
            self._pump()

    def _keep_alive(self) -> None:
        if (self.keepalive and self.state == "connected" and self.watchdog_ms > 0 and not self._inflight
                and time.monotonic() - self._last_write > self.watchdog_ms / 4000.0):
            self._submit(Pending("P", (), internal=True))


# -- devices and the process-wide registry ----------------------------------------------------------
_registry: dict[str, Link] = {}
_registry_lock = threading.Lock()


def _fgsim() -> Any:
    """``firmware/sim/fgsim.py`` (the firmware folder is not an installed package: imported by path)."""
    import importlib
    import sys
    from pathlib import Path
    root = str(Path(__file__).resolve().parents[2])
    if root not in sys.path:
        sys.path.insert(0, root)
    try:
        return importlib.import_module("firmware.sim.fgsim")
    except ImportError as exc:
        raise LinkError(f"device 'sim': cannot import firmware/sim/fgsim.py ({exc})") from exc


def sim_missing() -> str | None:
    """Why the emulated board cannot run here (None when it can)."""
    try:
        return _fgsim().missing()
    except LinkError as exc:
        return str(exc)


def _sim_board() -> tuple[Any, str, Callable[[], None]]:
    """Start the emulated board through ``firmware/sim/fgsim.py``; (handle, pty path, closer)."""
    fgsim = _fgsim()
    why = fgsim.missing()
    if why:
        raise LinkError(f"device 'sim': the firmware or the emulator harness cannot be built here: {why}; "
                        f"use --device mock")
    try:
        sim = fgsim.EmulatedBoard()
    except Exception as exc:   # HarnessError (build or start failed), OSError
        raise LinkError(f"device 'sim': could not start the emulator: {type(exc).__name__}: {exc}") from exc
    feeder = SensorFeeder(sim)
    feeder.start()
    sim.feeder = feeder          # tests compare the reports with what it simulates

    def close() -> None:
        feeder.stop()
        sim.close()
    return sim, sim.pty, close


def sharp_millivolts(distance_m: float) -> int:
    """The Sharp GP2Y0A21 output for a distance (inverse of PROTOCOL.md's d_cm = 27.86 V^-1.15).

    Out of range (0 or beyond 80 cm) gives 200 mV, below the firmware's 0.4 V floor.

    >>> sharp_millivolts(0.30), sharp_millivolts(0.0)
    (938, 200)
    """
    d_cm = distance_m * 100.0
    if not 10.0 <= d_cm <= 80.0:
        return 200
    return int(round(1000.0 * (27.86 / d_cm) ** (1 / 1.15)))


class SensorFeeder:
    """Drives the emulated board's analog inputs from the mock board's sensor physics.

    The emulator runs the real firmware but has no world around it: every
    ``period`` seconds this thread reads the axis positions from the harness's
    STEP counters, casts the IR ray from the constant-curvature tip pose
    against the mock board's obstacles (:meth:`flowgraph_nodes.live.mockboard.MockBoard.sense`'s
    model) and sets A0 (Sharp curve) and A1 (LM35, 10 mV per degC), so the
    ``sim`` loop is closed like the ``mock`` one.
    """

    def __init__(self, sim: Any, period: float = 0.01) -> None:
        from .mockboard import Kinematics, default_obstacles

        self.sim, self.period = sim, period
        self.kin, self.obstacles = Kinematics(), default_obstacles()
        self.temperature = 24.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fgsim-sensors", daemon=True)

    def sense(self, steps: Sequence[int]) -> tuple[float, float]:
        from .mockboard import nearest_obstacle

        best, temp = nearest_obstacle(self.kin, self.obstacles, steps)
        return best, (temp if temp is not None and best <= 0.8 else self.temperature)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            try:
                distance, temperature = self.sense(self.sim.steps())
                self.sim.set_adc(0, sharp_millivolts(distance))
                self.sim.set_adc(1, int(round(temperature * 10.0)))
            except Exception:      # the harness went away (closing): nothing left to feed
                return


def open_link(device: str, **options: Any) -> Link:
    """A new, started :class:`Link` for a device string (not shared: see :func:`acquire`)."""
    if device == "mock" or device.startswith("mock:"):
        from .mockboard import MockBoard
        board = MockBoard().start()
        link = Link(lambda: board.path, name=device, **options)
        link.board = board
        link._owned.append(board.stop)
    elif device == "sim":
        sim, path, closer = _sim_board()
        # resolved at every (re)connect: a re-plugged emulated board has a new pty path; it resets
        # when the port opens, like an Uno, so wait for its banner instead of losing the first H
        options.setdefault("wait_banner", True)
        link = Link(lambda: sim.pty, name=device, **options)
        link.board = sim
        link._owned.append(closer)
    else:
        options.setdefault("wait_banner", not device.startswith(("socket://", "loop://", "rfc2217://")))
        link = Link(device, name=device, **options)
    return link.start()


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


def acquire(device: str, **options: Any) -> Link:
    """The shared link of ``device`` (started on first use); pair each call with :func:`release`."""
    with _registry_lock:
        link = _registry.get(device)
        if link is None or link.state == "closed":
            link = open_link(device, **options)
            _registry[device] = link
        link.refcount += 1
        return link


def release(link: Link) -> None:
    """Drop one reference; the last one closes the link."""
    with _registry_lock:
        link.refcount -= 1
        if link.refcount > 0:
            return
        if _registry.get(link.name) is link:
            del _registry[link.name]
    link.close()
