"""Reading the board: ``sensor.in`` turns the periodic reports into distance, temperature and positions.

Design: it shares the link of its ``device`` with ``serial.out`` (:mod:`.sharing`; see
:mod:`.serial_out` for devices), subscribes to reports every ``period_ms`` and expires itself
every tick to pick up the newest report from the link's snapshot.  Lines with a bad checksum or
content are counted by the link and dropped; they never reach the graph.  The link's events (a
loss, a reconnect, a reset; :mod:`.serial_out` warns of them) are on ``event`` and ``events`` here
too, so a log of the sensor records them; a link that is not healthy when the graph closes makes
:meth:`SensorIn.close` fail (``flowgraph run`` exits 1).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from flowgraph import Node, Output, Param

from . import sharing
from .backends import DEVICE_DOC
from .errors import LinkError
from .link import HOME_CHOICES, HOME_DOC, await_handshake, event_row
from .scene import SCENE_DOC, Scene, scene_path
from .world import Kinematics, SensorView

__all__ = ["SensorIn"]


class SensorIn(Node):
    """The board's latest report: IR distance (m), temperature (degC), motor positions, timestamps, staleness.

    ``distance`` is 0 when the target is out of the sensor's range and nan before the first
    report; ``age`` is the time since the report arrived (inf before the first), ``stale`` is true
    when the age exceeds ``stale_after``.  ``malformed`` counts lines dropped for a bad checksum or
    a bad content.
    """

    type_name = "sensor.in"
    device = Param("mock", type=str, doc=DEVICE_DOC)
    period_ms = Param(20, type=int, unit="ms", doc="report period asked of the board (10..10000)")
    stale_after = Param(0.1, type=float, unit="s", doc="a report older than this is stale")
    connect_timeout = Param(3.0, type=float, unit="s", doc="how long setup waits for the first handshake")
    scene = Param("", type=str, doc=SCENE_DOC)
    home = Param("assume", type=str, choices=HOME_CHOICES, doc=HOME_DOC)
    distance = Output(type=float, unit="m", doc="IR distance (0: out of range; nan: no report yet)")
    temperature = Output(type=float, unit="degC", doc="the IR thermometer's object temperature (MLX90614)")
    positions = Output(type="array", unit="steps", doc="motor positions of the three axes (int array)")
    flags = Output(type=int, doc="1 moving, 2 watchdog tripped, 4 emergency stop, 8 clamped, 16 positions known, "
                                 "32 thermometer fault (temperature is the last good reading)")
    board_ms = Output(type=int, unit="ms", doc="the board's clock at the report")
    host_time = Output(type=float, unit="s", doc="host time (Unix) when the report arrived")
    age = Output(type=float, unit="s", doc="time since the report arrived")
    stale = Output(type=bool, doc="age > stale_after (or no report yet)")
    reports = Output(type=int, doc="reports received")
    malformed = Output(type=int, doc="lines dropped: bad checksum or bad content")
    state = Output(type=str, doc="link state")
    events = Output(type=int, doc="link events so far (losses, reconnects, resets, restores, ...)")
    event = Output(type=str, doc="the link's events since the previous compute, one line each with its time ('' if none)")
    event_row = Output(type=dict, doc="{time, events, event} of the latest events; changes only when events arrive, "
                                      "so a core.csv_write wired to it keeps an event log")
    world = Output(type=Scene, doc="a simulated board's scene (obstacles, warm targets; None for a real board)")
    view = Output(type=SensorView, doc="the IR ray from the tip (the mock board's arm model, from the positions) "
                                       "and a simulated board's obstacles: for previews")

    def setup(self) -> None:
        self.link = sharing.acquire(self.params["device"], owner=self.id, scene=scene_path(self),
                                    assume_home=self.params["home"] == "assume")
        self.link.subscribe(int(self.params["period_ms"]))
        self._next_event = 0
        self._row: dict[str, Any] | None = None
        self._info: dict[str, Any] = {"distance": None, "temperature": None, "stale": True}
        self._view: SensorView | None = None
        # a simulated board (mock, emulator) knows its world: its arm model and obstacles
        board = self.link.board
        board = getattr(board, "feeder", None) or board
        world = getattr(board, "world", None)
        self._kinematics = getattr(board, "kin", None) or Kinematics()
        self._obstacles = tuple(getattr(board, "obstacles", None) or ())
        self._scene = world.scene if world is not None else None
        if self.params["scene"] and world is None:
            self.warn(f"param 'scene': device {self.params['device']!r} is a real board, which has its own world; "
                      f"the scene is not used")
        await_handshake(self.link, float(self.params["connect_timeout"]))

    def tick(self, dt: float) -> bool:
        return True

    def compute(self) -> dict[str, Any]:
        snap = self.link.snapshot()
        if snap.fatal is not None:
            raise snap.fatal
        r = snap.latest_report
        malformed = snap.counters["checksum_errors"] + snap.counters["malformed"]
        events = self.link.events_since(self._next_event)
        count = snap.counters.get("link_events", 0)
        if events:
            self._next_event = events[-1].index + 1
        if events or self._row is None:
            self._row = event_row(events, count)
        link_events = {"events": count, "event": "\n".join(e.text for e in events), "event_row": self._row}
        if r is None:
            self._info = {"distance": None, "temperature": None, "stale": True}
            return {"distance": math.nan, "temperature": math.nan, "positions": np.zeros(3, dtype=int), "flags": 0,
                    "board_ms": 0, "host_time": math.nan, "age": math.inf, "stale": True, "reports": 0,
                    "malformed": malformed, "state": snap.state, "view": None, "world": self._scene, **link_events}
        age = snap.report_age()
        stale = age > float(self.params["stale_after"])
        distance = r.distance_mm / 1000.0
        v = self._view
        if v is None or v.positions != tuple(r.positions) or v.distance != distance:
            self._view = SensorView(self._kinematics, tuple(r.positions), distance, self._obstacles)
        self._info = {"distance": r.distance_mm / 1000.0, "temperature": r.temperature_centi / 100.0, "stale": stale}
        return {"distance": r.distance_mm / 1000.0, "temperature": r.temperature_centi / 100.0,
                "positions": np.array(r.positions, dtype=int), "flags": r.flags, "board_ms": r.ms,
                "host_time": snap.report_time, "age": age, "stale": stale,
                "reports": snap.counters["reports"], "malformed": malformed, "state": snap.state,
                "view": self._view, "world": self._scene, **link_events}

    def studio_info(self) -> dict[str, Any]:
        """The latest reading as ``flowgraph studio`` shows it: distance (m), temperature (degC), stale."""
        return self._info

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
