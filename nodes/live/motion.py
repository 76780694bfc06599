"""The motion profile of one stepper axis, as the firmware plans it: trapezoidal, no overshoot.

Design: each axis approaches its target with a velocity limited by ``max_speed``, by ``accel``
and by the braking distance, replanned at every update from its current state, so a new target
(latest wins) needs no special case: an axis moving away from it decelerates through zero and
comes back.  The mock board (:mod:`.mockboard`) advances three of them; the firmware's planner
(``firmware/README.md``, "Motion") does the same on the board.

The plan is remade every :data:`PLAN_PERIOD` (1 ms, as the firmware's main loop), whatever the
caller's ``dt``: a mock thread that a loaded machine wakes 50 ms late advances 50 planned
milliseconds, not one long step whose braking it could not resolve (it used to arrive with speed
to spare and overshoot its target, past the travel limit, by a few steps).

Examples
--------
>>> a = Axis(target=100)
>>> while a.moving:
...     a.update(0.001)
>>> a.steps, a.vel
(100, 0.0)
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Axis", "PLAN_PERIOD"]

#: seconds between replans, as the firmware's main loop (``firmware/README.md``, "Motion")
PLAN_PERIOD = 0.001


@dataclass
class Axis:
    """One stepper axis: position and velocity (floats), target and limits (steps, steps/s, steps/s^2)."""

    lo: int = -20000
    hi: int = 20000
    max_speed: float = 4000.0
    accel: float = 20000.0
    pos: float = 0.0
    vel: float = 0.0
    target: int = 0

    @property
    def steps(self) -> int:
        return int(round(self.pos))

    @property
    def moving(self) -> bool:
        return self.vel != 0.0 or self.steps != self.target

    def clamp(self, value: int) -> tuple[int, bool]:
        v = min(max(value, self.lo), self.hi)
        return v, v != value

    def stop_target(self) -> int:
        """Where a deceleration at ``accel`` from the current velocity comes to rest."""
        d = self.vel * self.vel / (2 * self.accel) if self.accel > 0 else 0.0
        return int(round(self.pos + math.copysign(d, self.vel)))

    def update(self, dt: float) -> None:
        """Advance by ``dt`` in replans of at most :data:`PLAN_PERIOD` (an axis at rest costs nothing)."""
        if dt <= 0 or not self.moving:
            return
        n = max(1, math.ceil(dt / PLAN_PERIOD - 1e-9))
        sub = dt / n
        for _ in range(n):
            self._replan(sub)
            if not self.moving:
                return

    def _replan(self, dt: float) -> None:
        """One replan over ``dt``: accelerate toward the target, brake so as to stop on it (no overshoot).

        The braking speed is the discrete one: from ``k a dt`` the axis stops after
        ``a dt^2 k (k + 1) / 2``, so ``k = (sqrt(8 |d| / (a dt^2) + 1) - 1) / 2`` for a distance ``d``.
        """
        d = self.target - self.pos
        adt = self.accel * dt
        if abs(d) < 0.5 and abs(self.vel) <= adt:
            self.pos, self.vel = float(self.target), 0.0
            return
        k = (math.sqrt(8 * abs(d) / (adt * dt) + 1) - 1) / 2
        want = math.copysign(min(self.max_speed, k * adt), d)
        self.vel += max(-adt, min(adt, want - self.vel))
        step = self.vel * dt
        if abs(step) >= abs(d) and (step > 0) == (d > 0):   # arrives within this update
            self.pos = float(self.target)
            if abs(self.vel) <= 2 * adt:      # the last braking step lands on the target
                self.vel = 0.0
        else:
            self.pos += step
