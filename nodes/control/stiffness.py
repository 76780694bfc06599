"""``control.adaptive_stiffness``: on contact, switch the stiffness state (pretension) to conform; restore it when free.

The paper's robot "can conform to obstacles or environmental changes simply by adjusting its
stiffness" (its Spatial Exploration result and the figure "Applied force and movements over time").
A stiffness state is a common shortening of the three tendons, the *pretension*
(``graphs/stiffness_states.yaml``: 45 mm high, 5 mm low; ``kinematics.robot``'s ``pretension``
input).  This node decides, tick by tick, which state the robot should be in and outputs the
pretension to command, ramped.

Contact, from two kinds of evidence, each tick:

* **distance**: the IR distance (m) is below ``contact_distance`` (a proximity: the Sharp
  GP2Y0A21 reads 10 to 80 cm, and nearer than 10 cm it reads like a farther object, so touching
  itself is caught by the tensions).  Hysteresis: once in contact, the distance says "free" only
  above ``release_distance``.  A distance of 0 is the sensor's "out of range": nothing near, free.
* **tension**: the tendon tensions the motors' positions imply (``tensions_measured``: a physics
  solve of the measured positions with the contact, or load cells) against those the free model
  predicts for the command (``tensions_model``); their relative mismatch
  ``max |T_measured - T_model| / max(max |T_model|, tension_floor)`` above ``tension_ratio``
  is contact (released below ``tension_release``).  For the m = 3 spine at 10 mm pretension a
  lateral 0.2 N on the end plate gives a mismatch of about 0.4; at 45 mm about 0.1, at 0.5 N 0.3.

A tick is a *contact tick* when either kind says contact, a *free tick* when neither does and at
least one kind has a usable reading, and neither otherwise.  **A stale or missing reading never
triggers a switch by itself**: a ``stale`` report (its distance and, coming with the same
report, its measured tensions), a nan or negative distance, a missing or non-finite tension
vector are no evidence at all, and such a tick breaks a run of contact or free ticks.

State machine: FREE -> CONTACT on the ``enter_ticks``-th consecutive contact tick; CONTACT -> FREE
on the ``release_ticks``-th consecutive free tick.  ``mode: conform`` asks for the ``low``
pretension in contact (comply with the obstacle) and ``high`` when free; ``mode: brace`` the
reverse.  The commanded ``pretension`` moves toward the state's at most ``ramp`` m per second
(time from the ``time`` input while it is finite and increasing, else the ticks' dt), so the
winders are never asked to jump; it starts at the free state's value.

Each compute is one sample: the node expires itself every tick, so in a loop that is one sample
per tick.  ``history`` holds the last ``history`` samples (time, pretension, target, contact,
distance, mismatch, tensions_model, tensions_measured) as read-only arrays, for
``control.force_plot`` (:mod:`.figures`).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from flowgraph.node import Input, Node, Output, Param

from ._readings import Clock, flag, number, vector

__all__ = ["AdaptiveStiffness", "Rolling", "relative_mismatch"]

FREE, CONTACT = "free", "contact"


def relative_mismatch(measured: np.ndarray, model: np.ndarray, floor: float) -> float:
    """``max |measured - model| / max(max |model|, floor)``: the tensions' relative mismatch (nan if any is not finite).

    >>> relative_mismatch(np.array([0.5, 0.25, 0.125]), np.array([0.25, 0.25, 0.25]), 0.1)
    1.0
    """
    if not (np.all(np.isfinite(measured)) and np.all(np.isfinite(model))):
        return math.nan
    with np.errstate(all="ignore"):
        scale = max(float(np.max(np.abs(model))), floor)
        r = float(np.max(np.abs(measured - model))) / scale
    return r if math.isfinite(r) else math.inf


class Rolling:
    """The last ``capacity`` samples of named columns, appended in O(1), read as read-only arrays.

    A column is a number per sample or a fixed-length vector per sample (its length from the first
    sample; :meth:`clear` before another length).

    >>> r = Rolling(2)
    >>> for t in range(3):
    ...     r.append({"time": t, "v": [t, -t]})
    >>> h = r.arrays()
    >>> h["time"].tolist(), h["v"].tolist(), h["time"].flags.writeable
    ([1.0, 2.0], [[1.0, -1.0], [2.0, -2.0]], False)
    >>> r.append({"time": 3, "v": [0, 0]}); len(r)
    2
    """

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self.clear()

    def clear(self) -> None:
        self._cols: dict[str, np.ndarray] = {}
        self._n = 0

    def __len__(self) -> int:
        return min(self._n, self.capacity)

    def append(self, row: dict[str, Any]) -> None:
        if not self._cols:
            for k, v in row.items():
                shape = (2 * self.capacity, *np.shape(v))
                self._cols[k] = np.zeros(shape, bool) if isinstance(v, (bool, np.bool_)) else np.full(shape, np.nan)
        if self._n == 2 * self.capacity:          # keep the newest capacity rows, at the front
            for c in self._cols.values():
                c[:self.capacity] = c[self.capacity:]
            self._n = self.capacity
        for k, v in row.items():
            self._cols[k][self._n] = v
        self._n += 1

    def arrays(self) -> dict[str, np.ndarray]:
        lo = max(0, self._n - self.capacity)
        out = {}
        for k, c in self._cols.items():
            a = c[lo:self._n].copy()
            a.setflags(write=False)
            out[k] = a
        return out


def _list_input(doc: str, unit: str | None = None, type: Any = float, default: Any = None) -> Input:
    return Input(default, type=type, unit=unit, access="list", doc=doc)


class AdaptiveStiffness(Node):
    """Detect contact (distance, or measured against predicted tendon tensions) and switch the pretension to conform.

    FREE -> CONTACT after ``enter_ticks`` consecutive contact ticks, CONTACT -> FREE after
    ``release_ticks`` consecutive free ticks; hysteresis on both kinds of evidence.  A stale or
    missing reading is no evidence: it never triggers a switch by itself.  The pretension command
    ramps at most ``ramp`` m/s.  See :mod:`flowgraph_nodes.control.stiffness`.
    """

    type_name = "control.adaptive_stiffness"
    mode = Param("conform", type=str, choices=("conform", "brace"),
                 doc="conform: low pretension in contact, high when free; brace: the reverse")
    high = Param(0.045, type=float, unit="m", doc="the high-stiffness state's pretension (stiffness_states.yaml)")
    low = Param(0.005, type=float, unit="m", doc="the low-stiffness state's pretension (stiffness_states.yaml)")
    contact_distance = Param(0.12, type=float, unit="m",
                             doc="a distance below this is contact (0 is out of range: free)")
    release_distance = Param(0.15, type=float, unit="m",
                             doc="in contact, the distance says free only above this (>= contact_distance)")
    tension_ratio = Param(0.25, type=float, doc="a relative tension mismatch above this is contact")
    tension_release = Param(0.15, type=float,
                            doc="in contact, the mismatch says free only below this (<= tension_ratio)")
    tension_floor = Param(0.1, type=float, unit="N", doc="least tension scale of the mismatch (a slack model tendon)")
    enter_ticks = Param(3, type=int, doc="consecutive contact ticks that switch to contact")
    release_ticks = Param(25, type=int, doc="consecutive free ticks that restore the free state")
    ramp = Param(0.02, type=float, unit="m/s", doc="largest rate of the pretension command (.inf: jump)")
    keep = Param(6000, type=int, doc="samples kept in the history output (6000: 2 minutes at 50 Hz)")

    distance = _list_input("IR distance (0: out of range, nan: none)", "m")
    stale = _list_input("the report is stale (its distance and measured tensions are no evidence)",
                        type=bool, default=False)
    tensions_model = _list_input("tendon tensions the free model predicts for the command, N values", "N", type="array")
    tensions_measured = _list_input("tendon tensions the motors' positions imply (physics with contact, load cells); "
                                    "optional", "N", type="array")
    time = _list_input("time of the reading; default: the sum of the ticks' dt", "s")

    pretension = Output(type=float, unit="m", doc="the pretension to command (ramped)")
    target = Output(type=float, unit="m", doc="the pretension of the current state (before the ramp)")
    state = Output(type=str, doc="'free' or 'contact'")
    contact = Output(type=bool, doc="state == 'contact'")
    reason = Output(type=str, doc="in contact: what said contact last, 'distance' or 'tension'; free: ''")
    mismatch = Output(type=float, doc="the tensions' relative mismatch this tick (nan: not compared)")
    switches = Output(type=int, doc="state changes so far")
    ticks_since_switch = Output(type=int, doc="samples since the last state change (or the start)")
    history = Output(type=dict, doc="the last samples: time, pretension, target, contact, distance, mismatch, "
                                    "tensions_model, tensions_measured (K x N), read-only arrays")

    def setup(self) -> None:
        p = self.params
        for name in ("high", "low"):
            if not math.isfinite(p[name]):
                raise ValueError(f"param '{name}': expected a finite pretension in m, got {p[name]}")
        if not p["contact_distance"] > 0:
            raise ValueError(f"param 'contact_distance': must be > 0 m, got {p['contact_distance']}")
        if not p["release_distance"] >= p["contact_distance"]:
            raise ValueError(f"param 'release_distance': must be >= contact_distance ({p['contact_distance']}), "
                             f"got {p['release_distance']}")
        if not p["tension_ratio"] > 0:
            raise ValueError(f"param 'tension_ratio': must be > 0, got {p['tension_ratio']}")
        if not 0 < p["tension_release"] <= p["tension_ratio"]:
            raise ValueError(f"param 'tension_release': must be in (0, tension_ratio = {p['tension_ratio']}], "
                             f"got {p['tension_release']}")
        if not p["tension_floor"] > 0:
            raise ValueError(f"param 'tension_floor': must be > 0 N, got {p['tension_floor']}")
        for name in ("enter_ticks", "release_ticks", "keep"):
            if p[name] < 1:
                raise ValueError(f"param '{name}': must be >= 1, got {p[name]}")
        if not p["ramp"] > 0:
            raise ValueError(f"param 'ramp': must be > 0 m/s (.inf for no limit), got {p['ramp']}")
        conform = p["mode"] == "conform"
        self._free_pre = p["high"] if conform else p["low"]
        self._contact_pre = p["low"] if conform else p["high"]
        self._clock = Clock()
        self._state = FREE
        self._reason = ""
        self._command = self._free_pre
        self._run = 0                      # consecutive ticks of the evidence that would switch
        self._switches = 0
        self._since = 0
        self._width: int | None = None
        self._rolling = Rolling(p["keep"])

    def tick(self, dt: float) -> bool:
        self._clock.tick(dt)
        return True                       # a sample every tick: the runs count ticks

    def compute(self, distance: Any, stale: Any, tensions_model: Any, tensions_measured: Any,
                time: Any) -> dict[str, Any]:
        d = number(distance, "distance")
        is_stale = flag(stale, "stale")
        model = vector(tensions_model, "tensions_model")
        measured = vector(tensions_measured, "tensions_measured")
        t = number(time, "time")
        if model is not None and measured is not None and model.size != measured.size:
            raise ValueError(f"input 'tensions_measured': {measured.size} values for the {model.size} "
                             f"tendons of tensions_model")
        dt, now = self._clock.step(t)

        contact_by, free_seen, mismatch = self._evidence(d, is_stale, model, measured)
        self._advance(contact_by, free_seen)
        target = self._contact_pre if self._state == CONTACT else self._free_pre
        step = self.params["ramp"] * dt if dt > 0 else 0.0
        lo, hi = self._command - step, self._command + step
        self._command = float(min(max(target, lo), hi)) if step < math.inf else target

        self._record(now, target, d, mismatch, model, measured)
        return {"pretension": self._command, "target": target, "state": self._state, "contact": self._state == CONTACT,
                "reason": self._reason, "mismatch": mismatch, "switches": self._switches,
                "ticks_since_switch": self._since, "history": self._rolling.arrays()}

    # -- the decision ---------------------------------------------------------------------------
    def _evidence(self, d: float | None, stale: bool, model: np.ndarray | None,
                  measured: np.ndarray | None) -> tuple[str, bool, float]:
        """(the kind that says contact or '', whether a usable reading says free, the mismatch)."""
        p = self.params
        in_contact = self._state == CONTACT
        by_distance = by_tension = False
        free_seen = False
        if not stale and d is not None and not math.isnan(d) and d >= 0.0:
            near = p["release_distance"] if in_contact else p["contact_distance"]
            if 0.0 < d < near or (in_contact and d == near):
                by_distance = True
            else:
                free_seen = True          # beyond the threshold, or 0: out of range
        mismatch = math.nan
        if not stale and model is not None and measured is not None:
            mismatch = relative_mismatch(measured, model, p["tension_floor"])
            if not math.isnan(mismatch):
                limit = p["tension_release"] if in_contact else p["tension_ratio"]
                if mismatch > limit or (in_contact and mismatch == limit):
                    by_tension = True
                else:
                    free_seen = True
        kind = "tension" if by_tension else "distance" if by_distance else ""
        return kind, free_seen and not kind, mismatch

    def _advance(self, contact_by: str, free_seen: bool) -> None:
        p = self.params
        self._since += 1
        if self._state == FREE:
            self._run = self._run + 1 if contact_by else 0
            if self._run >= p["enter_ticks"]:
                self._state, self._reason = CONTACT, contact_by
                self._switched()
        else:
            if contact_by:
                self._reason = contact_by
            self._run = self._run + 1 if free_seen else 0
            if self._run >= p["release_ticks"]:
                self._state, self._reason = FREE, ""
                self._switched()

    def _switched(self) -> None:
        self._switches += 1
        self._since = 0
        self._run = 0

    # -- the history ----------------------------------------------------------------------------
    def _record(self, now: float, target: float, d: float | None, mismatch: float, model: np.ndarray | None,
                measured: np.ndarray | None) -> None:
        width = model.size if model is not None else measured.size if measured is not None else self._width
        if width is not None and self._width is not None and width != self._width:
            self.warn(f"the tensions changed from {self._width} to {width} values: history restarted")
            self._rolling.clear()
        if width is not None:
            self._width = width
        n = self._width or 0
        row = {"time": now, "pretension": self._command, "target": target, "contact": self._state == CONTACT,
               "distance": math.nan if d is None else d, "mismatch": mismatch,
               "tensions_model": model if model is not None else np.full(n, np.nan),
               "tensions_measured": measured if measured is not None else np.full(n, np.nan)}
        if self._rolling._cols and self._rolling._cols["tensions_model"].shape[1:] != (n,):
            self._rolling.clear()         # the first tensions after samples without any
        self._rolling.append(row)
