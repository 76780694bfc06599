"""The host side of the serial protocol: a :class:`Link` is one connection to one board.

A link opens its port with pyserial (``serial.serial_for_url``, at whatever URL or path its
``locate`` callable names at each (re)connect: the back-ends of :mod:`.backends` supply it), and
runs a background thread that handshakes, reads and splits lines, dispatches replies (by sequence
number), reports, status lines and events, retries, keeps the board's watchdog fed, and
reconnects after the port vanishes.  Requests are written on the caller's thread (no wake-up
delay) under the link's lock; a new target is written by the link thread, woken from its read
(pyserial's ``cancel_read``), so the tick that sets it never waits on a port write.  Readers outside the link see it through :meth:`Link.snapshot`, one
immutable :class:`~flowgraph_nodes.live.snapshot.LinkSnapshot` taken under that lock, and
:meth:`Link.health` and :meth:`Link.events_since`.

- **Flow control**: grbl's character counting: the bytes of commands sent but not yet answered
  never exceed the board's 64-byte receive buffer (``flow="count"``), or one command in flight
  (``flow="single"``).  The immediate characters ``?`` and ``!`` are not counted.
- **Retries**: ``err <seq> 1`` (checksum) or no answer within ``ack_timeout`` resends the command
  with a new sequence number, up to ``retries`` times.
- **Targets**: :meth:`Link.set_target` keeps only the latest; it is written when the flow
  control allows, so a link slower than the tick coalesces targets (latest wins).  After a
  reconnect or a watchdog event the latest target is sent again, *if* the board's positions are
  known (below).  The board echoes the arguments of every command it accepts (``T``: the targets
  it took); an echo that differs from what was sent (a line that lost a byte and still passed the
  CRC, about 1 in 256 of those) sends the command again before anything relies on it.
- **Nothing unsendable is built**: a target or argument that is not an int32, or a line that
  would be too long, is refused with ValueError on the caller's thread before it is queued; the
  link thread never drops a port (and so never resets an Uno) over a line it built itself.
- **Connecting** (:meth:`Link._connect`, in named steps): open the port, wait for the banner if the
  board resets when opened (a real Uno), send ``H`` and wait for its answer, check the protocol
  version and the axes, establish the positions (below), then start the session (watchdog,
  report subscription, latest target).  A board that answers in version 1 framing is refused
  (:class:`VersionMismatch` naming the firmware to flash).
- **Positions** (the safety rule: motors move only when commanded from a known position): the
  handshake says the board's boot id and whether its positions are known.  At the first
  connection, a board whose positions are unknown (it just started) is taken to be at home and
  declared zero (``Z``), as every run has assumed (``assume_home=False``: send nothing until the
  positions are set).  After any *reconnect* to a board that reset (positions unknown), the link
  sends ``A`` with the last positions the board acknowledged at rest (two status or report lines
  that agree, with no target in flight; the link polls ``?`` for them while it has none) before any
  target; if it has none (the axes were moving when the link was lost), it sends no target at
  all until :meth:`Link.home` or :meth:`Link.set_positions`, and :meth:`Link.health` says why.
- **Reconnect**: a serial exception (port gone) sets the state to ``disconnected``; the thread
  retries opening with a backoff (50 ms doubling to 1 s), handshakes, re-subscribes reports,
  re-sends the watchdog timeout and the latest target, and the state is ``connected`` again.
  A protocol version mismatch is final: state ``error`` and :class:`VersionMismatch`; so is an
  unexpected error in the link's own code (it stops sending rather than loop reconnecting).
- **Events**: losses, reconnects, re-subscriptions, board resets, restored positions, homing
  needed, watchdog and emergency stops are :class:`LinkEvent` s: counted (``losses``, ``resets``,
  ... in the counters), kept for :meth:`Link.events_since` (the nodes put them on their outputs
  and status), and logged once each, with the time, on the ``flowgraph.live`` logger (stderr
  under ``flowgraph run``).

Which device to open is :mod:`.backends`' business (``mock://``, ``sim://``, ports, pyserial
URLs); sharing one link between the nodes of a process is :mod:`.sharing`'s.  What stands alone
lives beside this module: the send window (:mod:`.flow`), line framing
(:class:`~flowgraph_nodes.live.protocol.LineSplitter`) and the snapshot (:mod:`.snapshot`).  The
rest stays together, one class: the thread, the connection steps and the dispatch of the board's
lines share one lock and one state, and splitting them would only spread that state over files.
"""
from __future__ import annotations

import collections
import datetime
import itertools
import logging
import math
import threading
import time
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Callable, Sequence

from . import protocol as sp
from .errors import LinkError, VersionMismatch
from .flow import Pending, SendWindow, check_flow
from .snapshot import COUNTERS, LatencyStats, LinkSnapshot, latency_stats

__all__ = ["Link", "LinkError", "VersionMismatch", "Pending", "LinkEvent", "LinkHealth", "LINK_OPTIONS", "HOME_CHOICES",
           "HOME_DOC", "EVENT_COUNTERS", "await_handshake", "event_row", "int32_steps"]

#: the options a link can be asked for (and re-configured with, see :meth:`Link.configure`)
LINK_OPTIONS = ("baudrate", "flow", "ack_timeout", "retries", "wait_banner", "banner_timeout", "handshake_timeout",
                "keepalive", "read_timeout", "write_timeout", "assume_home")

#: the ``home`` param of the live nodes: what a first connection does with a board that does not know
#: its positions (it just started): the link option ``assume_home``
HOME_CHOICES = ("assume", "wait")
HOME_DOC = ("a board that just started does not know where its axes are: assume, take them to be at home (declare "
            "zero, as every run has); wait, send no target until they are declared (serial.out's declare_home, "
            "after putting the arm at home) or set; the same on every node of one board (flowgraph run --home)")

#: how a host establishes unknown positions, as the messages that block targets say
HOW_TO_HOME = "declared at home (serial.out's declare_home; Link.home: Z) or set (Link.set_positions: A)"

#: counters of the link's own events, beside :data:`~flowgraph_nodes.live.snapshot.COUNTERS`
EVENT_COUNTERS = ("losses", "resets", "restores", "resubscriptions", "homing_required", "echo_mismatches",
                  "legacy_lines", "link_events")

#: the commands whose ``ok`` echoes their arguments (``T`` echoes the targets it took, checked on its own)
ECHOED = frozenset("RWLA")

#: how often the link asks ``?`` while it knows no rest positions (seconds)
REST_POLL = 0.05

log = logging.getLogger("flowgraph.live")


@dataclass(frozen=True)
class LinkEvent:
    """One thing that happened to a link: ``lost``, ``reconnected``, ``resubscribed``, ``board_reset``,
    ``homed``, ``homing_required``, ``echo_mismatch``, ``watchdog``, ``estop`` or ``failed`` (for good).

    ``index`` counts the link's events from 0; ``time`` is host Unix time; ``level`` is
    ``"warning"`` for what someone should look at (a loss, a reset, motion stopped), else ``"info"``.

    >>> LinkEvent(0, 0.0, "lost", "write failed", "warning").text.endswith("lost: write failed")
    True
    """

    index: int
    time: float
    name: str
    detail: str
    level: str = "info"

    @property
    def stamp(self) -> str:
        """The time as ``YYYY-MM-DD HH:MM:SS.mmm`` (local)."""
        return datetime.datetime.fromtimestamp(self.time).isoformat(sep=" ", timespec="milliseconds")

    @property
    def text(self) -> str:
        return f"{self.stamp} {self.name}: {self.detail}"


def event_row(events: Sequence[LinkEvent], count: int) -> dict[str, Any]:
    """``{time, events, event}`` for a log: when the latest of ``events`` happened, how many so far, what.

    >>> event_row([], 0)
    {'time': '', 'events': 0, 'event': ''}
    >>> event_row([LinkEvent(4, 0.0, "lost", "write failed")], 5)["event"]
    'lost: write failed'
    """
    return {"time": events[-1].stamp if events else "", "events": count,
            "event": "\n".join(f"{e.name}: {e.detail}" for e in events)}


@dataclass(frozen=True)
class LinkHealth:
    """Whether a link can drive its board now, and why not (from :meth:`Link.health`).

    ``healthy`` means connected, no fatal error, positions known and the latest target not
    refused; ``problem`` says what is wrong ("" when healthy).
    """

    healthy: bool
    problem: str
    state: str
    #: the board's positions are established (homed, restored or set): targets go out
    positions_known: bool
    #: the boot id of the board this session talks to (None before the first handshake)
    boot_id: int | None
    #: the last positions the board acknowledged at rest (what a restore after a reset uses)
    rest_positions: tuple[int, ...] | None
    #: the link's events so far, and of them losses and board resets
    events: int
    losses: int
    resets: int


def int32_steps(steps: Sequence[Any], what: str = "target") -> tuple[int, ...]:
    """``steps`` as one int32 per axis, or ValueError saying what is wrong (nothing is sent then).

    >>> int32_steps([1, -2, 3.0])
    (1, -2, 3)
    >>> int32_steps([1e20, 0, 0])
    Traceback (most recent call last):
    ...
    ValueError: target axis 0: 1e+20 is outside the protocol's int32 range -2147483648..2147483647
    """
    if len(steps) != sp.AXES:
        raise ValueError(f"a {what} needs {sp.AXES} step counts, got {len(steps)}")
    out = []
    for k, s in enumerate(steps):
        try:
            f = float(s)
        except (TypeError, ValueError):
            raise ValueError(f"{what} axis {k}: {s!r} is not a number") from None
        if not math.isfinite(f):
            raise ValueError(f"{what} axis {k}: {s!r} is not finite")
        if not sp.INT32_MIN <= f <= sp.INT32_MAX:
            raise ValueError(f"{what} axis {k}: {s!r} is outside the protocol's int32 range "
                             f"{sp.INT32_MIN}..{sp.INT32_MAX}")
        if f != int(f):
            raise ValueError(f"{what} axis {k}: {s!r} is not a whole number of steps")
        out.append(int(s) if isinstance(s, int) else int(f))
    return tuple(out)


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
        Send a ping when the host has written nothing for a quarter of the watchdog timeout, and
        poll ``?`` for the rest positions while none are known (off: the host stays silent, and
        the board's watchdog sees it).
    assume_home
        At the first connection, take a board whose positions are unknown to be at home (``Z``);
        False: send no target until :meth:`home` or :meth:`set_positions`.
    """

    def __init__(self, locate: Callable[[], str | None] | str, *, name: str = "", board: Any = None,
                 on_close: Callable[[], None] | None = None, baudrate: int = sp.BAUDRATE, flow: str = "count",
                 ack_timeout: float = 0.25, retries: int = 5, wait_banner: bool = False, banner_timeout: float = 2.5,
                 handshake_timeout: float = 2.0, report_ms: int = 0, watchdog_ms: int = 1000, keepalive: bool = True,
                 read_timeout: float = 0.002, write_timeout: float = 0.5, assume_home: bool = True):
        self._locate = locate if callable(locate) else (lambda: locate)
        self.name = name or (locate if isinstance(locate, str) else "link")
        self._window = SendWindow(check_flow(flow))
        self.baudrate = baudrate
        self.ack_timeout, self.retries = ack_timeout, retries
        self.wait_banner, self.banner_timeout, self.handshake_timeout = wait_banner, banner_timeout, handshake_timeout
        self.report_ms, self.watchdog_ms, self.keepalive = report_ms, watchdog_ms, keepalive
        self.read_timeout, self.write_timeout = read_timeout, write_timeout
        self.assume_home = assume_home
        self.board: Any = board
        self._on_close = on_close
        self.lock = threading.RLock()
        # the state below changes under the lock; readers outside the link use snapshot()
        self.state = "connecting"
        self.fatal: BaseException | None = None
        self.last_error = ""
        self.board_info: dict[str, Any] = {}
        self.banner: sp.Banner | None = None
        self.counters = dict.fromkeys(COUNTERS + EVENT_COUNTERS, 0)
        self.latencies: collections.deque[float] = collections.deque(maxlen=1000)
        self._latency_stats: tuple[int, LatencyStats] = (0, LatencyStats())   # (samples so far, their stats)
        self._latency_samples = 0
        self.latest_report: sp.Report | None = None
        self.latest_report_time: float | None = None      # host time.time() of receipt
        self.latest_report_mono: float | None = None
        self.latest_status: sp.Status | None = None
        self.events: collections.deque[LinkEvent] = collections.deque(maxlen=1000)
        self.target: tuple[int, ...] | None = None          # the latest wanted target
        self.acked_target: tuple[int, ...] | None = None    # the last target the board accepted
        self.clamp_mask = 0
        self.target_refused = ""
        # positions: what the board's handshake and lines say, and what the host may restore
        self.boot_id: int | None = None
        self._session_boot: int | None = None   # the boot id of the last session established
        self._reset_boot: int | None = None     # the boot id whose reset was last counted
        self.positions_known = False
        self.rest_positions: tuple[int, ...] | None = None
        self._rest_candidate: tuple[int, ...] | None = None
        self._blocked = ""                 # why no target goes out though connected ("" when none)
        self._echo_misses = 0
        self._target_dirty = False
        self._port: Any = None
        self._lines = sp.LineSplitter()
        self._last_write = 0.0
        self._last_poll = 0.0
        self._status_waiters: list[threading.Event] = []
        self._connected = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._listeners: list[Callable[[Any], None]] = []
        self._connected_once = False
        self._lost_at: float | None = None
        self._attempts = 0
        self._legacy: list[sp.Message] = []  # version 1 lines seen while connecting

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
            if self.state != "error":
                self.state = "closed"       # first: closing is no loss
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
        ValueError
            If the command cannot be sent at all (an argument beyond int32, a line too long):
            refused here, before anything is queued.
        LinkError
            If the link is not connected, or for a ``T`` while the board's positions are unknown.
        """
        values = int32_steps(args, f"command {letter}") if letter in ("T", "A") else tuple(int(a) for a in args)
        sp.command(sp.SEQ_MOD - 1, letter, *values)         # the longest it can be: raises if unsendable
        with self.lock:
            if self.state != "connected":
                raise LinkError(f"{self.name}: not connected ({self.state}{': ' + self.last_error if self.last_error else ''})")
            if letter == "T" and not self.positions_known:
                raise LinkError(f"{self.name}: no target is sent while the board's positions are unknown: {self._blocked}")
            p = Pending(letter, values)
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
        """Make ``steps`` the latest target; it is sent as soon as the flow control (and the positions) allow.

        Raises
        ------
        ValueError
            If ``steps`` is not one whole, finite int32 per axis; the target in force stays.
        """
        target = int32_steps(steps)
        with self.lock:
            self.target = target
            self._target_dirty = True
            port = self._port
            wake = getattr(port, "cancel_read", None) if self.state == "connected" else None
            if wake is None and self.state == "connected":
                self._pump()             # a port the thread cannot be woken from: write it here
        if wake is not None:
            # the link thread writes it, woken from its read now: a port write can block (a full
            # buffer, a busy machine) and the caller is the tick
            try:
                wake()
            except Exception:            # the port closed meanwhile: the thread sends it on reconnect
                pass

    def home(self, timeout: float = 2.0) -> sp.Reply:
        """Declare the axes' current positions zero (``Z``, at rest only): after homing them by hand."""
        return self.call("Z", timeout=timeout)

    def set_positions(self, positions: Sequence[int], timeout: float = 2.0) -> sp.Reply:
        """Tell the board where its axes are (``A``, at rest only), e.g. after measuring them."""
        return self.call("A", *int32_steps(positions, "position"), timeout=timeout)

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

    def _latency(self) -> LatencyStats:
        """The round trips' statistics, sorted again only when a sample came in (snapshots are per tick)."""
        count, stats = self._latency_stats
        if count != self._latency_samples:
            stats = LatencyStats.of(list(self.latencies))
            self._latency_stats = (self._latency_samples, stats)
        return stats

    def snapshot(self) -> LinkSnapshot:
        """Everything a reader may want of the link, consistent and immutable (taken under the lock)."""
        with self.lock:
            return LinkSnapshot(
                name=self.name, state=self.state, last_error=self.last_error, fatal=self.fatal,
                board_info=_frozen(self.board_info), banner=self.banner, counters=_frozen(self.counters),
                latency=self._latency(), in_flight=len(self._window.in_flight),
                peak_budget=self._window.peak, latest_report=self.latest_report,
                report_time=self.latest_report_time, report_monotonic=self.latest_report_mono,
                latest_status=self.latest_status, target=self.target, acked_target=self.acked_target,
                clamp_mask=self.clamp_mask, target_refused=self.target_refused, report_ms=self.report_ms,
                watchdog_ms=self.watchdog_ms)

    def health(self) -> LinkHealth:
        """Whether the link can drive its board now, and why not (see :class:`LinkHealth`)."""
        with self.lock:
            if self.fatal is not None:
                problem = str(self.fatal)
            elif self.state != "connected":
                since = f" since {_stamp(time.time() - (time.monotonic() - self._lost_at))}" if self._lost_at else ""
                problem = (f"{self.name}: {self.state}{since}"
                           f"{' (' + self.last_error + ')' if self.last_error else ''}")
            elif not self.positions_known:
                problem = f"{self.name}: {self._blocked or 'the board positions are unknown'}"
            elif self.target_refused:
                problem = f"{self.name}: the board refused the latest target: {self.target_refused}"
            else:
                problem = ""
            c = self.counters
            return LinkHealth(not problem, problem, self.state, self.positions_known, self.boot_id,
                              self.rest_positions, c["link_events"], c["losses"], c["resets"])

    def events_since(self, index: int) -> list[LinkEvent]:
        """The link's events numbered ``index`` and later, oldest first (the last 1000 are kept)."""
        with self.lock:
            first = self.events[0].index if self.events else 0      # indices are consecutive
            return list(itertools.islice(self.events, max(0, index - first), None))

    # -- events (under the lock) -----------------------------------------------------------------
    def _record(self, name: str, detail: str, level: str = "info") -> LinkEvent:
        event = LinkEvent(self.counters["link_events"], time.time(), name, detail, level)
        self.counters["link_events"] += 1
        self.events.append(event)
        log.log(logging.WARNING if level == "warning" else logging.INFO, "%s %s: %s: %s",
                event.stamp, self.name, name, detail)
        return event

    def _block(self, why: str) -> None:
        """No target goes out until the positions are set: say why, once."""
        self.positions_known = False
        self._target_dirty = self.target is not None
        if self._blocked != why:
            self._blocked = why
            self.counters["homing_required"] += 1
            self._record("homing_required", why, "warning")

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
            try:
                framed = window.frame(p.letter, p.args)
            except ValueError as exc:       # unsendable (request() refuses these first): fail it, keep the port
                window.queue.popleft()
                self.counters["failed"] += 1
                p.finish(error=LinkError(f"{self.name}: {p.letter} cannot be sent: {exc}"))
                continue
            if framed is None:
                return
            window.queue.popleft()
            self._write_cmd(p, *framed)
        if (self._target_dirty and self.target is not None and self.state == "connected" and self.positions_known
                and not self._positions_pending()):
            try:
                framed = window.frame("T", self.target)
            except ValueError as exc:       # set_target() refuses these first
                self._target_dirty = False
                self.target_refused = f"cannot be sent: {exc}"
                return
            if framed is None:
                return
            self._target_dirty = False
            self._write_cmd(Pending("T", self.target, internal=True), *framed)

    def _write_cmd(self, p: Pending, seq: int, data: bytes) -> None:
        self._window.mark_sent(p, seq, data, time.perf_counter())
        self.counters["sent"] += 1
        if p.letter == "T":                 # the board may move now: its rest positions are no longer known
            self.rest_positions = self._rest_candidate = None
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

    def _positions_pending(self) -> bool:
        """An ``A`` or ``Z`` not yet answered (and its echo checked): a target waits for it."""
        return any(q.letter in "AZ" for q in (*self._window.in_flight.values(), *self._window.queue))

    def _t_in_flight(self) -> bool:
        return any(q.letter == "T" for q in self._window.in_flight.values())

    # -- the thread ------------------------------------------------------------------------------
    def _run(self) -> None:
        backoff = 0.05
        while not self._stop.is_set():
            if self._port is None:
                try:
                    self._connect()
                    backoff = 0.05
                except VersionMismatch as exc:
                    self._fail(exc)
                    return
                except Exception as exc:   # port absent, open failed, no answer: try again later
                    with self.lock:
                        self._drop_port(f"{type(exc).__name__}: {exc}")
                        self.last_error = f"{type(exc).__name__}: {exc}"
                        self._attempts += 1
                    self._stop.wait(backoff)
                    backoff = min(backoff * 2, 1.0)
                continue
            port = self._port
            try:
                self._read_once()
                with self.lock:
                    if self._target_dirty and self.state == "connected":
                        self._pump()
                    self._check_timeouts()
                    self._keep_alive()
                    self._poll_rest()
            except OSError as exc:   # SerialException (an OSError) and the like: the port vanished
                with self.lock:
                    if self._port is port:
                        self._drop_port(f"{type(exc).__name__}: {exc}")
            except Exception as exc:
                if self._port is not port:      # the port was closed under the read by another thread
                    continue
                # a bug in the link's own code: stop driving the board rather than reconnect (and reset it) in a loop
                self._fail(LinkError(f"{self.name}: internal error in the link thread, the link is stopped: "
                                     f"{type(exc).__name__}: {exc}"), exc)
                return

    def _fail(self, exc: BaseException, cause: BaseException | None = None) -> None:
        """The link ends for good: state ``error`` with ``exc`` as the fatal error."""
        if cause is not None:
            exc.__cause__ = cause
        with self.lock:
            self.fatal = exc
            self.last_error = str(exc)
            self._drop_port(str(exc))
            self.state = "error"
            self._record("failed", str(exc), "warning")

    # -- connecting, step by step -----------------------------------------------------------------
    def _connect(self) -> None:
        """Open, (banner), handshake, check the board, establish its positions, start the session; raises to retry later."""
        self._open_port()
        if self.wait_banner:
            self._await_banner(self.banner_timeout, fresh=True)
        reply = self._handshake()
        info = self._board_info(reply)
        self._establish_positions(info)
        self._start_session(info)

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
            self._legacy = []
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
        """Read until the board's banner arrives (``fresh``: a new one) or ``timeout`` passes.

        A version 1 banner ends the wait too (the handshake then refuses that board).
        """
        if fresh:
            self.banner = None
        deadline = time.monotonic() + timeout
        while (self.banner is None and not self._legacy_banner() and time.monotonic() < deadline
               and self._port is not None):
            self._read_once()

    def _exchange(self, p: Pending, timeout: float, what: str) -> sp.Reply:
        """Send an internal command while connecting and wait for its answer (retried on timeouts like any)."""
        with self.lock:
            self._submit(p)
        deadline = time.monotonic() + timeout
        while not p.done.is_set():
            if len(self._legacy) >= 2:      # a version 1 board answers in its framing: it cannot understand us
                raise self._legacy_refusal()
            if time.monotonic() > deadline or self._stop.is_set():
                raise LinkError(f"{self.name}: no answer to {what} within {timeout} s")
            self._read_once()
            with self.lock:
                self._check_timeouts()
            if self._port is None:
                raise LinkError(f"{self.name}: port lost during {what}")
        if p.error is not None:
            raise p.error
        assert p.reply is not None
        return p.reply

    def _handshake(self) -> sp.Reply:
        """Send ``H <version>`` and wait for its answer."""
        return self._exchange(Pending("H", (sp.PROTOCOL_VERSION,), internal=True), self.handshake_timeout,
                              "the handshake")

    def _legacy_banner(self) -> sp.Banner | None:
        return next((m for m in self._legacy if isinstance(m, sp.Banner)), None)

    def _legacy_refusal(self) -> VersionMismatch:
        b = self._legacy_banner()
        board = f"the board ({b.firmware} {b.version})" if b else "the board"
        return VersionMismatch(
            f"{self.name}: protocol version mismatch: this host speaks protocol version {sp.PROTOCOL_VERSION}, "
            f"{board} speaks protocol version {sp.LEGACY_VERSION} (its lines carry XOR checksums); refusing to "
            f"continue: flash the firmware in {sp.FIRMWARE_DIR} (build it with 'bash firmware/build.sh', flash "
            f"firmware/build/flowgraph_fw.ino.hex with avrdude as firmware/README.md says)")

    def _board_info(self, reply: sp.Reply) -> dict[str, Any]:
        """The board's answer to ``H``: firmware, version, protocol, axes, boot id, positions known; refuses another protocol."""
        if not reply.ok:
            if reply.code == sp.ERR_VERSION:
                self._await_banner(min(self.banner_timeout, 0.5))      # the banner names the board's version
                b = self.banner
                theirs = (f"the board ({b.firmware} {b.version}) speaks protocol version {b.protocol}" if b
                          else "the board speaks another protocol version")
                raise VersionMismatch(f"{self.name}: protocol version mismatch: this host speaks protocol version "
                                      f"{sp.PROTOCOL_VERSION}, {theirs}; refusing to continue (update the firmware "
                                      f"in {sp.FIRMWARE_DIR} or the host)")
            raise LinkError(f"{self.name}: handshake refused: err {reply.code} ({reply.message})")
        vals = reply.values
        try:
            name, version, proto, axes = vals[0], vals[1], int(vals[2]), int(vals[3])
        except (IndexError, ValueError):
            raise LinkError(f"{self.name}: malformed handshake reply {vals!r}") from None
        if proto != sp.PROTOCOL_VERSION:
            hint = (f"flash the firmware in {sp.FIRMWARE_DIR} (bash firmware/build.sh)" if proto < sp.PROTOCOL_VERSION
                    else "update the host")
            raise VersionMismatch(f"{self.name}: protocol version mismatch: this host speaks protocol version "
                                  f"{sp.PROTOCOL_VERSION}, the board ({name} {version}) speaks {proto}; refusing to "
                                  f"continue ({hint})")
        if axes != sp.AXES:
            raise VersionMismatch(f"{self.name}: the board has {axes} axes, this host drives {sp.AXES}")
        try:
            boot, known = int(vals[4]), vals[5] == "1"
        except (IndexError, ValueError):
            raise LinkError(f"{self.name}: malformed handshake reply {vals!r} (no boot id and positions flag)") from None
        return {"firmware": name, "version": version, "protocol": proto, "axes": axes, "boot_id": boot,
                "positions_known": known}

    def _establish_positions(self, info: dict[str, Any]) -> None:
        """Before any target: make sure the board's positions are the axes' (see the module docstring)."""
        boot, known = info["boot_id"], info["positions_known"]
        first, previous = not self._connected_once, self._session_boot
        with self.lock:
            self.boot_id = boot
            self._blocked = "" if known else self._blocked
            counted, self._reset_boot = self._reset_boot == boot, boot     # one reset counted once, however many attempts
        if known:
            with self.lock:
                if not first and boot != previous and not counted:
                    self.counters["resets"] += 1
                    self._record("board_reset", f"the board restarted (boot id {previous} -> {boot}) and its "
                                                f"positions were set since (by another host): taken as they are",
                                 "warning")
                self.positions_known = True
            return
        if first:
            if self.assume_home:
                reply = self._exchange(Pending("Z", (), internal=True), self.handshake_timeout,
                                       "Z (declaring the start home)")
                with self.lock:
                    if reply.ok:
                        self._record("homed", f"the board (boot id {boot}) did not know its positions at the first "
                                              f"connection: the axes are taken to be at home, declared zero")
                    else:
                        self._block(f"the board (boot id {boot}) does not know its positions and refused to declare "
                                    f"them zero (err {reply.code}: {reply.message}): no target is sent until they "
                                    f"are {HOW_TO_HOME}")
            else:
                with self.lock:
                    self._block(f"the board (boot id {boot}) does not know its positions: no target is sent until "
                                f"they are {HOW_TO_HOME}")
            return
        # the board reset since the last session: its step counters restarted at 0, the axes did not move
        with self.lock:
            if not counted:
                self.counters["resets"] += 1
            rest = self.rest_positions
        reset = f"the board reset (boot id {previous} -> {boot}) and lost its positions"
        if rest is None:
            with self.lock:
                self._record("board_reset", f"{reset}; the axes were not confirmed at rest when the link was "
                                            f"lost, so there are no positions to restore", "warning")
                self._block(f"{reset}: no target is sent until the axes are {HOW_TO_HOME}")
            return
        reply = self._exchange(Pending("A", rest, internal=True), self.handshake_timeout, "A (restoring the positions)")
        with self.lock:
            if reply.ok:
                self.counters["restores"] += 1
                self._record("board_reset", f"{reset}: positions restored to {list(rest)}, the last it acknowledged "
                                            f"at rest, before any target", "warning")
            else:
                self._record("board_reset", f"{reset}; restoring them was refused: err {reply.code} "
                                            f"({reply.message})", "warning")
                self._block(f"{reset} and refused their restoring (err {reply.code}): no target is sent until the "
                            f"axes are {HOW_TO_HOME}")

    def _start_session(self, board_info: dict[str, Any]) -> None:
        """Connected: send the watchdog timeout, the report subscription and the latest target."""
        with self.lock:
            self.board_info = board_info
            reconnect = self._connected_once
            if reconnect:
                self.counters["reconnects"] += 1
                down = f" after {time.monotonic() - self._lost_at:.1f} s" if self._lost_at is not None else ""
                self._record("reconnected", f"reconnected{down} ({self._attempts + 1} attempt"
                                            f"{'s' if self._attempts else ''}), board boot id {board_info['boot_id']}")
            self._connected_once = True
            self._session_boot = board_info["boot_id"]
            self._lost_at, self._attempts = None, 0
            self.state = "connected"
            self.last_error = ""
            self._submit(Pending("W", (self.watchdog_ms,), internal=True))
            if self.report_ms:
                self._submit(Pending("R", (self.report_ms,), internal=True, note="resubscribe" if reconnect else ""))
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
            if self.state == "connected":
                self.counters["losses"] += 1
                self._lost_at = time.monotonic()
                self._record("lost", f"link lost: {why}", "warning")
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
                self._legacy_line(line)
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
                self._observe(msg.positions, msg.flags)
            elif isinstance(msg, sp.Status):
                self.latest_status = msg
                waiters, self._status_waiters = self._status_waiters, []
                for ev in waiters:
                    ev.set()
                self._observe(msg.positions, msg.flags)
            elif isinstance(msg, sp.Event):
                self._event(msg)
            elif isinstance(msg, sp.Banner):
                self.banner = msg
                if self.state == "connected" and msg.boot_id != self.boot_id:
                    # the board restarted under an open port: a new session (and a positions check) is needed
                    self._drop_port(f"the board reset (banner of boot id {msg.boot_id})")
        for fn in self._listeners:
            try:
                fn(msg)
            except Exception:  # a listener's bug must not kill the reader thread
                pass

    def _legacy_line(self, line: bytes) -> None:
        """A line failing the CRC that is a valid version 1 line: a version 1 board (refused while connecting)."""
        try:
            msg = sp.parse_line(line, sp.LEGACY_VERSION)
        except sp.ProtocolError:
            return
        self.counters["legacy_lines"] += 1
        if self.state == "connecting":
            self._legacy.append(msg)

    def _observe(self, positions: tuple[int, ...], flags: int) -> None:
        """A report or status line: track the rest positions, notice a board that lost its positions."""
        if self.state != "connected":
            return
        if not flags & sp.FLAG_POSITIONS_KNOWN:
            if self.positions_known:
                self._drop_port("the board reports its positions unknown (it reset)")
            return
        if flags & sp.FLAG_MOVING:
            self.rest_positions = self._rest_candidate = None
        elif not self._t_in_flight():
            # at rest with every target answered: two lines that agree are the board's acknowledged positions
            if positions == self._rest_candidate:
                self.rest_positions = positions
            else:
                self.rest_positions, self._rest_candidate = None, positions

    def _event(self, msg: sp.Event) -> None:
        self.counters["events"] += 1
        if msg.name in ("watchdog", "estop"):
            self.counters[msg.name] += 1
        what = {"watchdog": "the board's watchdog stopped the axes (no byte from the host in time)",
                "estop": "emergency stop: the axes stopped at once (latched until X)"}.get(msg.name, "a board event")
        self._record(msg.name, what, "warning")
        if (msg.name == "watchdog" and self.target is not None and self.state == "connected"
                and self.positions_known):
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
            if p.letter == "T" and r.code == sp.ERR_POSITIONS_UNKNOWN:
                # the board reset unnoticed (its banner lost): a new session checks the positions
                self._drop_port("the board refused a target: its positions are unknown (it reset)")
                return
        self._pump()

    def _accepted(self, p: Pending, r: sp.Reply, now: float) -> None:
        if p.letter in ECHOED and r.values != tuple(str(a) for a in p.args):
            # the board executed another command than sent (a line that lost a byte passed the CRC), or
            # its answer changed on the way: send it again (what it set is replaced by the right one)
            self.counters["echo_mismatches"] += 1
            self._record("echo_mismatch", f"sent {p.letter} {list(p.args)}, the board acknowledged "
                                          f"{p.letter} {list(r.values)}: sent again", "warning")
            self._retry(p, "echo mismatch")
            return
        self.counters["acked"] += 1
        p.rtt = now - p.sent_at
        self.latencies.append(p.rtt)
        self._latency_samples += 1
        if p.letter == "T":
            self._target_accepted(p, r)
        elif p.letter in ("Z", "A"):
            # the board's positions are set, at rest: they are known, and what a later restore uses
            known = tuple(p.args) if p.letter == "A" else (0,) * sp.AXES
            if not p.internal:      # a host's own homing (Link.home, set_positions, serial.out's declare_home)
                self._record("homed", "the axes were declared at home, positions zero (Z)" if p.letter == "Z" else
                             f"the axes' positions were set to {list(known)} (A)")
            self.positions_known = True
            self._blocked = ""
            self.rest_positions = self._rest_candidate = known
            if self.target is not None:
                self._target_dirty = True
        elif p.letter == "R" and p.note == "resubscribe" and self.report_ms:
            self.counters["resubscriptions"] += 1
            self._record("resubscribed", f"reports every {self.report_ms} ms again")
        p.finish(reply=r)

    def _target_accepted(self, p: Pending, r: sp.Reply) -> None:
        """A ``T`` answered ``ok <seq> <mask> <t0> <t1> <t2>``: check the echo, note the clamping."""
        try:
            mask = int(r.values[0]) if r.values else 0
            echo = tuple(int(v) for v in r.values[1:1 + sp.AXES])
        except ValueError:
            mask, echo = 0, ()
        if len(echo) == sp.AXES and any(e != a if not mask >> k & 1 else e == a
                                        for k, (e, a) in enumerate(zip(echo, p.args))):
            # the board took another target than sent (or says so): a line changed past the CRC
            self.counters["echo_mismatches"] += 1
            self._echo_misses += 1
            self._record("echo_mismatch", f"sent the target {list(p.args)}, the board acknowledged {list(echo)}"
                                          f"{': sent again' if self._echo_misses <= 3 else ''}", "warning")
            if self._echo_misses > 3:
                self._window.queue.appendleft(Pending("S", (), internal=True))
                self._block(f"the board acknowledged other targets than sent {self._echo_misses} times in a row: "
                            f"stopped; check the wiring")
            elif p.args == self.target:
                self._target_dirty = True
            return
        self._echo_misses = 0
        self.acked_target = p.args
        self.clamp_mask = mask
        if self.clamp_mask:
            self.counters["clamped"] += 1
        self.target_refused = ""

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

    def _poll_rest(self) -> None:
        """Ask ``?`` while no rest positions are known, so that a reset finds something to restore."""
        now = time.monotonic()
        if (self.keepalive and self.state == "connected" and self.positions_known and self.rest_positions is None
                and now - self._last_poll >= REST_POLL and not self._t_in_flight()
                and (self.latest_report_mono is None or now - self.latest_report_mono >= REST_POLL)):
            self._last_poll = now
            self._write_raw(b"?")


def _frozen(mapping: dict[str, Any]) -> MappingProxyType[str, Any]:
    return MappingProxyType(dict(mapping))


def _stamp(t: float) -> str:
    return datetime.datetime.fromtimestamp(t).isoformat(sep=" ", timespec="milliseconds")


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
