"""The world around the emulated board: a thread that plays the sensors the firmware reads.

Design: the emulator (:mod:`.fgsim`) runs the real firmware but has nothing around it.  Every
``period`` seconds a :class:`SensorFeeder` reads the axis positions from the harness's STEP
counters, casts the IR ray from the constant-curvature tip pose against the mock board's
obstacles (the same world model as the mock board: :mod:`flowgraph_nodes.live.world`), and sets
A0 on the Sharp sensor's curve and A1 at the LM35's 10 mV per degC.  So the ``sim://`` loop is
closed as the ``mock://`` one is.  It lives here, beside the harness it drives, not in the host's
link, which knows nothing of emulators.

Examples
--------
>>> sharp_millivolts(0.30), sharp_millivolts(0.0)
(938, 200)
"""
from __future__ import annotations

import threading
from typing import Protocol, Sequence

from flowgraph_nodes.live.world import Kinematics, Obstacle, default_obstacles, nearest_obstacle

__all__ = ["SensorFeeder", "sharp_millivolts", "SENSOR_RANGE_M"]

#: the Sharp GP2Y0A21's range (m): beyond it the firmware reports 0 (out of range)
SENSOR_RANGE_M = (0.10, 0.80)


class Harness(Protocol):
    """What the feeder needs of the emulated board (:class:`~.fgsim.EmulatedBoard` has it)."""

    def steps(self) -> tuple[int, int, int]: ...

    def set_adc(self, channel: int, millivolts: int) -> None: ...


def sharp_millivolts(distance_m: float) -> int:
    """The Sharp GP2Y0A21 output for a distance (inverse of PROTOCOL.md's d_cm = 27.86 V^-1.15).

    Out of range (0 or beyond 80 cm) gives 200 mV, below the firmware's 0.4 V floor.
    """
    d_cm = distance_m * 100.0
    if not 10.0 <= d_cm <= 80.0:
        return 200
    return int(round(1000.0 * (27.86 / d_cm) ** (1 / 1.15)))


class SensorFeeder:
    """Drives the emulated board's analog inputs from the world model (see the module docstring).

    Parameters
    ----------
    sim
        The emulated board (``steps()`` and ``set_adc()``).
    period
        Seconds between updates.
    kinematics, obstacles
        The arm and what is around it (default: the mock board's, a plate 0.45 m above the base).
    temperature
        Ambient temperature in degC (what A1 reads unless a warm obstacle is in view).
    """

    def __init__(self, sim: Harness, period: float = 0.01, *, kinematics: Kinematics | None = None,
                 obstacles: Sequence[Obstacle] | None = None, temperature: float = 24.0) -> None:
        self.sim, self.period = sim, period
        self.kin = kinematics or Kinematics()
        self.obstacles = list(default_obstacles() if obstacles is None else obstacles)
        self.temperature = temperature
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fgsim-sensors", daemon=True)

    def sense(self, steps: Sequence[int]) -> tuple[float, float]:
        """Distance along the IR ray (m, inf when nothing is hit) and the temperature seen, for axis positions."""
        best, temp = nearest_obstacle(self.kin, self.obstacles, steps)
        return best, (temp if temp is not None and best <= SENSOR_RANGE_M[1] else self.temperature)

    def start(self) -> "SensorFeeder":
        """Start the thread; returns self."""
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread (idempotent)."""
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
