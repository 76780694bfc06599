"""Driving the board: ``serial.out`` sends axis targets over the serial protocol.

Design: a node names its board with the ``device`` param, a URL whose scheme picks the back-end
(:mod:`.backends`: ``mock://`` or ``mock``, ``sim://`` or ``sim``, a port path such as
``/dev/ttyACM0``, ``socket://host:port`` and the other pyserial URLs); ``flowgraph run --device
VALUE`` sets it on every node that has one.  The connection itself is a
:class:`~flowgraph_nodes.live.link.Link` shared through :mod:`.sharing` (one per device in the
process), so ``serial.out`` and ``sensor.in`` in one graph talk over one port; nodes that ask
for the same device with different link options get an error naming both.  The link runs in a
background thread (reading, acknowledgements, retries, watchdog keep-alive, reconnects); the
node never waits on the port during a tick, and reads the link only through its public
snapshot (:meth:`~flowgraph_nodes.live.link.Link.snapshot`) and methods.

``serial.out`` sends a ``T`` command only when the target changes; if the link is slower than the
tick, only the latest target is sent (latest wins).  Its outputs refresh every tick.

Safety (``firmware/PROTOCOL.md``, "Positions"): a target that is not finite or does not fit the
protocol's int32 is an error on the node and nothing is sent (within int32 the board clamps each
axis to its travel and ``clamped`` says so, identically on the mock and the firmware).  The link
sends no target while the board's positions are unknown (after a reset it restores them first);
``positions_known`` says whether targets go out.  What happens to the link (a loss, a reconnect,
a board reset, a restore, a watchdog stop) is an *event*: each is a warning on the node (when it
needs attention), a line on stderr with its time (the ``flowgraph.live`` logger), and the text of
``event`` for one compute, so a ``core.csv_write`` wired to it records it; ``events`` counts them.
A link that is not healthy when the graph closes (not connected, positions unknown, the latest
target refused) makes :meth:`SerialOut.close` fail, which ``flowgraph run`` turns into exit code 1.

Homing: a board that just started does not know where its axes are.  With ``home: assume`` (the
default, as every run has done) the first connection takes them to be at home and declares them
zero.  With ``home: wait`` (or ``flowgraph run --home wait``) nothing is sent until the operator puts
the arm at home and raises ``declare_home`` (false, then true: a studio toggle, say), which sends
``Z``; the board refuses it while the axes move, and the node warns.  A graph that starts with
``declare_home`` true declares nothing: only a rise does.

For ``flowgraph studio``: :meth:`SerialOut.emergency_stop` sends the protocol's stop ``S`` (as
``enable: false`` does) and holds: no target goes out until ``enable`` is set false and then true
again (or the node is rebuilt); :meth:`SerialOut.studio_info` is the link's state for the page.
"""
from __future__ import annotations

import collections
import math
from typing import Any

from flowgraph import Input, Node, Output, Param

from . import protocol as sp
from . import sharing
from .backends import DEVICE_DOC
from .errors import LinkError
from .link import HOME_CHOICES, HOME_DOC, LinkEvent, await_handshake, event_row, int32_steps
from .scene import SCENE_DOC, scene_path

__all__ = ["SerialOut"]

def _link_options(params: dict[str, Any]) -> dict[str, Any]:
    """The link options this node asks for (see :mod:`.sharing`): only those it has params for."""
    options: dict[str, Any] = {"assume_home": params["home"] == "assume"}
    if "ack_timeout" in params:
        options["ack_timeout"] = float(params["ack_timeout"])
    return options



class SerialOut(Node):
    """Send absolute step targets for the three axes to the board; link state, latency and counters out.

    ``steps`` is three step counts (winder steps; floats are rounded).  A target is sent when it
    changes (latest wins when the link is slower than the tick) and acknowledged asynchronously;
    ``acked`` says whether the board has accepted the latest one, ``clamped`` which axes it
    clamped to their travel limits.  ``enable`` false sends a stop (decelerate and hold) once.
    The link reconnects by itself when the port vanishes and re-sends the latest target, once the
    board's positions are known again (restored after a reset).  A non-finite target, or one
    beyond int32, is an error on the node: nothing is sent.  ``event`` carries what happened to
    the link since the previous compute (one line per event, with its time; "" when nothing did).
    """

    type_name = "serial.out"
    device = Param("mock", type=str, doc=DEVICE_DOC)
    watchdog_ms = Param(1000, type=int, unit="ms", doc="board watchdog timeout (0: off)")
    ack_timeout = Param(0.25, type=float, unit="s", doc="resend a command not answered within this time")
    connect_timeout = Param(3.0, type=float, unit="s", doc="how long setup waits for the first handshake")
    scene = Param("", type=str, doc=SCENE_DOC)
    home = Param("assume", type=str, choices=HOME_CHOICES, doc=HOME_DOC)
    steps = Input(None, access="list", doc="three absolute step targets (None: send nothing)")
    enable = Input(True, type=bool, doc="false: stop the motors (decelerate and hold)")
    declare_home = Input(False, type=bool, doc="false, then true: the axes are at home now: declare their positions "
                                               "zero (Z; the board refuses while they move)")
    state = Output(type=str, doc="connecting, connected, disconnected, error or closed")
    latency = Output(type=float, unit="s", doc="last acknowledgement round trip")
    latency_median = Output(type=float, unit="s", doc="median acknowledgement round trip")
    counters = Output(type=dict, doc="sent, acked, retries, timeouts, checksum_errors, malformed, reconnects, ...")
    errors = Output(type=int, doc="retries + timeouts + checksum errors + malformed lines + failed + board refusals "
                                  "+ link losses + echo mismatches + targets refused on the node")
    clamped = Output(type=list, doc="per axis: the board clamped the last accepted target")
    acked = Output(type=bool, doc="the board accepted the latest target")
    rate = Output(type=float, unit="Hz", doc="acknowledged commands per second (last second)")
    positions_known = Output(type=bool, doc="the board's positions are established: targets go out")
    events = Output(type=int, doc="link events so far (losses, reconnects, resets, restores, ...)")
    event = Output(type=str, doc="the link's events since the previous compute, one line each with its time ('' if none)")
    event_row = Output(type=dict, doc="{time, events, event} of the latest events; changes only when events arrive, "
                                      "so a core.csv_write wired to it keeps an event log")

    def setup(self) -> None:
        self.link = sharing.acquire(self.params["device"], owner=self.id, scene=scene_path(self),
                                    **_link_options(self.params))
        self._stopped = False
        self._acks: collections.deque[tuple[float, int]] = collections.deque()
        self._next_event = 0                  # the first link event this node has not shown
        self._refused = 0                     # targets refused here, never sent (each counted once)
        self._last_refused: str | None = None
        self._row: dict[str, Any] | None = None
        self._held = False                    # an emergency stop holds until enable goes false, then true
        self._home_seen: bool | None = None   # declare_home's last value (None: none yet; its first is no edge)
        self._homing: Any = None              # the Z in flight, until its answer is seen
        self._info: dict[str, Any] = {"state": self.link.snapshot().state, "rate": 0.0, "latency_ms": None,
                                      "errors": 0, "held": False}
        await_handshake(self.link, float(self.params["connect_timeout"]))
        if self.link.snapshot().watchdog_ms != self.params["watchdog_ms"]:
            self.link.set_watchdog(int(self.params["watchdog_ms"]))

    def tick(self, dt: float) -> bool:
        return True                             # refresh state, latency and counters every tick

    def compute(self, steps: Any, enable: bool, declare_home: bool = False) -> dict[str, Any]:
        link = self.link
        before = link.snapshot()
        if before.fatal is not None:
            raise before.fatal
        self._declare_home(bool(declare_home))
        if not enable:
            self._held = False                # enable false, then true, releases an emergency stop
        elif self._held:
            self.warn("held by an emergency stop: no target is sent; set enable false, then true, to resume")
        if steps is not None:
            target = self._target(steps)      # a target that cannot be sent raises here: nothing is sent
            if target is not None and enable and not self._held:
                self._stopped = False
                if target != before.target:
                    link.set_target(target)
        if not enable and not self._stopped and before.connected:
            try:
                link.request("S")
                self._stopped = True
            except LinkError:
                pass
        if before.target_refused:
            self.warn(f"the board refused the target: {before.target_refused}")
        events = self._new_events()
        health = link.health()
        if health.state == "connected" and not health.positions_known:
            self.warn(f"no target is sent: {health.problem}")
        # one snapshot a compute: the link thread writes the new target after this tick anyway
        snap = before
        c = snap.counters
        errors = snap.errors + c["errors"] + c.get("losses", 0) + c.get("echo_mismatches", 0) + self._refused
        rate = self._ack_rate(snap.taken_at, c["acked"])
        latency = snap.latency.last
        self._info = {"state": snap.state, "rate": round(rate, 1),
                      "latency_ms": round(latency * 1e3, 3) if math.isfinite(latency) else None,
                      "errors": errors, "held": self._held}
        return {"state": snap.state, "latency": snap.latency.last, "latency_median": snap.latency.median,
                "counters": snap.as_dict(), "errors": errors, "clamped": snap.clamped,
                "acked": snap.target_acked, "rate": rate,
                "positions_known": health.positions_known, "events": health.events,
                "event": "\n".join(e.text for e in events), "event_row": self._event_row(events, health.events)}

    def _declare_home(self, value: bool) -> None:
        """On declare_home's rise (false, then true; not its first value, so that a graph that starts with it
        true homes nothing): send ``Z``; a refusal (the axes moving, the link down) is a warning."""
        rose, self._home_seen = self._home_seen is False and value, value
        p, self._homing = self._homing, None
        if p is not None:
            if not p.done.is_set():
                self._homing = p
            elif p.error is not None or (p.reply is not None and not p.reply.ok):
                why = p.error if p.error is not None else f"err {p.reply.code}: {p.reply.message}"
                self.warn(f"declare_home: the board did not take the axes' home: {why}")
        if rose:
            if self._homing is not None:
                self.warn("declare_home: a declaration is still waiting for its answer: this one is not sent")
                return
            try:
                self._homing = self.link.request("Z")
            except LinkError as exc:
                self.warn(f"declare_home: not sent: {exc}")

    def emergency_stop(self) -> None:
        """Stop the motors now (the protocol's ``S``: decelerate and hold) and send no target until
        ``enable`` goes false, then true.

        Raises
        ------
        LinkError
            If the stop cannot be sent (the link is not connected); the hold applies all the same.
        """
        self._held = True
        self._stopped = True
        self.link.request("S")

    def studio_info(self) -> dict[str, Any]:
        """The link as ``flowgraph studio`` shows it: state, rate (commands/s), latency_ms, errors, held."""
        return self._info

    def _event_row(self, events: list[LinkEvent], count: int) -> dict[str, Any]:
        """The CSV row of the latest events (the same object until new ones arrive: no new row)."""
        if events or self._row is None:
            self._row = event_row(events, count)
        return self._row

    def _new_events(self) -> list[LinkEvent]:
        """The link's events since the previous compute; those that need attention become warnings."""
        events = self.link.events_since(self._next_event)
        if events:
            self._next_event = events[-1].index + 1
        for e in events:
            if e.level == "warning":
                self.warn(e.text)
        return events

    def _ack_rate(self, now: float, acked: int) -> float:
        """Acknowledged commands per second over about the last second."""
        self._acks.append((now, acked))
        while len(self._acks) > 2 and now - self._acks[0][0] > 1.0:
            self._acks.popleft()
        t0, a0 = self._acks[0]
        return (acked - a0) / (now - t0) if now > t0 else 0.0

    def _target(self, steps: Any) -> tuple[int, ...] | None:
        """The target as step counts; None (warned) when it is not three numbers.

        Raises
        ------
        ValueError
            For a target that is not finite or beyond int32: an error on the node, nothing sent
            (the target in force stays).
        """
        values = steps.tolist() if hasattr(steps, "tolist") else steps
        if not isinstance(values, (list, tuple)) or len(values) != sp.AXES:
            self.warn(f"steps must be {sp.AXES} numbers, got {values!r}")
            return None
        try:
            floats = [float(v) for v in values]
        except (TypeError, ValueError):
            self.warn(f"steps must be numbers, got {values!r}")
            return None
        try:
            if not all(math.isfinite(v) for v in floats):
                raise ValueError(f"steps must be finite numbers, got {values!r}")
            return int32_steps([round(v) for v in floats], "steps")
        except ValueError as exc:
            if repr(values) != self._last_refused:     # the same bad input, tick after tick, is one refusal
                self._last_refused = repr(values)
                self._refused += 1
            raise ValueError(f"{exc}; nothing sent (the board keeps its last target; within int32 it clamps "
                             f"each axis to its travel)") from None

    def close(self) -> None:
        """Release the link; fail (``flowgraph run`` exits 1) if the link ends unhealthy."""
        link = getattr(self, "link", None)
        if link is None:
            return
        self.link = None
        health = link.health()
        sharing.release(link, owner=self.id)
        if not health.healthy:
            raise LinkError(f"the link ended unhealthy: {health.problem} ({health.losses} losses, "
                            f"{health.resets} board resets, {health.events} link events)")
