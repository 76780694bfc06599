"""The world around the emulated board: a thread that plays the sensors the firmware reads.

Design: the emulator (:mod:`.fgsim`) runs the real firmware but has nothing around it.  Every
``period`` seconds a :class:`SensorFeeder` reads the axis positions from the harness's STEP
counters and asks the world (:class:`~flowgraph_nodes.live.world.World`, the mock board's own:
the arm with its contact, a scene, the data-sheet sensor models) what the end effector senses;
it sets A0 to the Sharp sensor's voltage (its noise included) and the emulated MLX90614's
object and ambient temperatures, which the firmware reads over I2C.  So the ``sim://`` loop is
closed as the ``mock://`` one is.  It lives here, beside the harness it drives, not in the host's
link, which knows nothing of emulators.

Examples
--------
>>> sharp_millivolts(0.30), sharp_millivolts(0.90), sharp_millivolts(0.05) > sharp_millivolts(0.10)
(938, 361, False)
"""
from __future__ import annotations

import threading
from typing import Protocol, Sequence

from flowgraph_nodes.live.scene import Scene, scene_from_obstacles
from flowgraph_nodes.live.sensors import SharpGP2Y0A21
from flowgraph_nodes.live.world import Kinematics, Obstacle, World, default_obstacles

__all__ = ["SensorFeeder", "sharp_millivolts", "SENSOR_RANGE_M"]

#: the Sharp GP2Y0A21's range (m): beyond it the firmware reports 0 (out of range)
SENSOR_RANGE_M = (0.10, 0.80)


class Harness(Protocol):
    """What the feeder needs of the emulated board (:class:`~.fgsim.EmulatedBoard` has it)."""

    def steps(self) -> tuple[int, int, int]: ...

    def set_adc(self, channel: int, millivolts: int) -> None: ...

    def set_thermometer(self, object_c: float, ambient_c: float) -> None: ...


_SHARP = SharpGP2Y0A21(noise_v=0.0)


def sharp_millivolts(distance_m: float) -> int:
    """The Sharp GP2Y0A21 output for a distance, without noise (:class:`~flowgraph_nodes.live.sensors.SharpGP2Y0A21`).

    Over 10..80 cm the inverse of PROTOCOL.md's d_cm = 27.86 V^-1.15; beyond, below the firmware's
    0.4 V floor; nearer than 10 cm the voltage falls again (an ambiguous, farther-looking reading).
    """
    return int(round(1000.0 * float(_SHARP.volts(distance_m, noise=False))))


class SensorFeeder:
    """Drives the emulated board's analog inputs from the world model (see the module docstring).

    Parameters
    ----------
    sim
        The emulated board (``steps()``, ``set_adc()`` and ``set_thermometer()``).
    period
        Seconds between updates.
    kinematics, obstacles
        The arm and what is around it (default: the mock board's, a plate 0.45 m above the base).
    temperature
        Ambient temperature in degC of ``obstacles`` (what the thermometer reads with no warm object in view).
    scene, world
        A :class:`~flowgraph_nodes.live.scene.Scene` instead of ``obstacles`` (its ambient wins), or a
        whole :class:`~flowgraph_nodes.live.world.World` (scene, arm, sensor models), as the mock board takes.
    noise
        The sensors' data-sheet noise (False: exact readings).
    """

    def __init__(self, sim: Harness, period: float = 0.01, *, kinematics: Kinematics | None = None,
                 obstacles: Sequence[Obstacle] | None = None, temperature: float = 24.0,
                 scene: Scene | None = None, world: World | None = None, noise: bool = True) -> None:
        self.sim, self.period = sim, period
        if world is None:
            if scene is None:
                scene = scene_from_obstacles(default_obstacles() if obstacles is None else obstacles, temperature)
            world = World(scene, kinematics, noise=noise, thermometer_period=0.05)
        self.world = world
        self.kin = world.kin
        self.temperature = world.scene.ambient
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fgsim-sensors", daemon=True)

    @property
    def obstacles(self) -> list[Obstacle]:
        """The world's obstacles, ``[(mesh, temperature or None)]``."""
        return self.world.obstacles

    def sense(self, steps: Sequence[int]) -> tuple[float, float]:
        """Distance along the IR ray (m, inf when nothing is hit) and the object temperature seen, for axis positions."""
        r = self.world.sense(steps)
        return r.distance, r.temperature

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
                r = self.world.sense(self.sim.steps())
                self.sim.set_adc(0, int(round(r.volts * 1000.0)))
                self.sim.set_thermometer(r.temperature, r.ambient)
            except Exception:      # the harness went away (closing): nothing left to feed
                return
