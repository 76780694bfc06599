"""The mock board's world: the arm's kinematics, the obstacles and the IR ray cast against them.

Design: what the board would sense depends on where the arm is and what is around it, not on
the board itself; this module answers that question from the axis positions alone, so both the
pure-Python :class:`~flowgraph_nodes.live.mockboard.MockBoard` and the emulator's sensor feeder
(``flowgraph_firmware.sim.feeder``) close the loop with the same physics.

- **Tendons** (the same convention as ``graphs/live_track.yaml``): a positive step pays tendon
  out; ``dL_i = steps_i / (steps_per_rev * microsteps) * 2 pi * winder_radius`` (defaults 200
  steps/rev, 16 microsteps, 10 mm winder radius).
- **End effector**: a constant-curvature arm (Webster and Jones 2010; the model of
  :mod:`flowgraph_nodes.robot.curvature`, extensible) of rest length ``length`` (0.15 m) with three tendons at
  radius ``tendon_radius`` (0.05 m) and angles 0, 120, 240 deg.  With ``dL`` the tendon length
  changes and ``m`` their mean, the bend is
  ``theta d (cos phi, sin phi) = -(2/3) sum_i (dL_i - m) (cos phi_i, sin phi_i)`` (the arm bends
  toward the shortened tendon) and the arc length is ``length + m``.  The tip lies at
  ``(r (1 - cos theta) cos phi, r (1 - cos theta) sin phi, r sin theta)`` with ``r = s / theta``;
  the sensor looks along the tip tangent ``(sin theta cos phi, sin theta sin phi, cos theta)``.
- **IR ray**: from the tip along the tangent against the obstacle meshes (the scene's compiled
  Moller-Trumbore, :func:`~.scene.ray_triangles`).  Default obstacle: a 1 m
  square plate 0.45 m above the base.  An obstacle may carry a temperature (a warm target).
- **The world** (:class:`World`): the arm, a :class:`~.scene.Scene` and the sensors of
  :mod:`.sensors` together, so the mock board and the emulator's feeder ask one object what the
  board senses.  **Contact**: the arm's body (its arc, sampled as a polyline) cannot pass through
  an object: when the commanded bend would take it in, the object pushes it back to the largest
  fraction of the commanded bend, in the same direction, whose arc is free (found by bisection),
  so the reached pose differs from the commanded one near obstacles, as on the real robot; the
  sensors look from the reached pose.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Optional, Sequence

import numpy as np

from ..robot.curvature import arc_frame, arc_position, fit_tendons
from .scene import Scene, default_scene, mesh_preview, ray_triangles, scene_from_obstacles
from .sensors import MLX90614, SharpGP2Y0A21, firmware_distance_mm

__all__ = ["Kinematics", "Obstacle", "SensorView", "World", "Reading", "raycast", "default_obstacles",
           "load_obstacle"]

#: an obstacle: a mesh (``trimesh.Trimesh``) and its temperature in degC (None: ambient)
Obstacle = tuple[Any, Optional[float]]


@dataclass
class Kinematics:
    """Steps -> tendon length changes -> constant-curvature tip pose (see the module docstring).

    The arc is :mod:`flowgraph_nodes.robot.curvature`'s model of an extensible segment: the tendons' common-mode
    change lengthens the arc.
    """

    length: float = 0.15
    tendon_radius: float = 0.05
    winder_radius: float = 0.01
    steps_per_rev: int = 200
    microsteps: int = 16
    angles: tuple[float, ...] = (0.0, 2 * math.pi / 3, 4 * math.pi / 3)

    def tendon_dL(self, steps: Sequence[float]) -> np.ndarray:
        return np.asarray(steps, float) / (self.steps_per_rev * self.microsteps) * 2 * math.pi * self.winder_radius

    def tip(self, steps: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """Tip position and unit direction (base frame, metres) for axis positions in steps.

        >>> p, d = Kinematics().tip([0, 0, 0])
        >>> p.round(3).tolist(), d.tolist()
        ([0.0, 0.0, 0.15], [0.0, 0.0, 1.0])
        """
        theta, phi, arc = self.bend(steps)
        return arc_position(theta, phi, arc), arc_frame(theta, phi)[:, 2]

    def bend(self, steps: Sequence[float]) -> tuple[float, float, float]:
        """The commanded bend ``theta`` (rad), its direction ``phi`` (rad) and the arc length (m)."""
        dL = self.tendon_dL(steps)
        # the bend from the tendons' fit; their common mode stretches the arc (never below 1 um)
        theta, phi, extension, _ = fit_tendons(dL, self.tendon_radius, self.angles)
        return float(theta), float(phi), max(self.length + float(extension), 1e-6)

    def backbone(self, theta: float, phi: float, arc: float, samples: int = 16) -> np.ndarray:
        """Points along the arm's arc from the base to the tip (samples + 1, 3)."""
        u = np.linspace(0.0, 1.0, samples + 1)
        return arc_position(u * theta, phi, u * arc)


def raycast(mesh: Any, origin: Sequence[float], direction: Sequence[float]) -> float:
    """Distance from ``origin`` along unit ``direction`` to ``mesh`` (a trimesh.Trimesh); inf if missed.

    The scene's ray query (:func:`~.scene.ray_triangles`), for one mesh and one ray.

    >>> import trimesh
    >>> raycast(trimesh.creation.box((1, 1, 0.1)), [0, 0, -1], [0, 0, 1])
    0.95
    """
    dist, _ = ray_triangles(np.asarray(mesh.triangles, float), np.asarray(origin, float), np.asarray(direction, float))
    return float(dist[0])


@dataclass(frozen=True)
class Reading:
    """What the end effector senses at one instant (SI units, base frame)."""

    distance: float            # true distance along the IR ray (inf: nothing)
    volts: float               # the Sharp sensor's output
    reported: float            # the distance the firmware reports for that voltage (0: out of range)
    temperature: float         # the thermometer's object temperature (degC)
    ambient: float             # degC
    tip: np.ndarray
    direction: np.ndarray
    contact: bool              # the commanded bend was pushed back by an object
    bend_fraction: float       # reached bend / commanded bend (1: free)


class World:
    """The arm, the scene and the sensors: what a simulated board senses (see the module docstring).

    >>> w = World(noise=False)
    >>> r = w.sense([0, 0, 0])
    >>> round(r.distance, 3), round(r.reported, 3), r.contact
    (0.3, 0.3, False)
    """

    def __init__(self, scene: Scene | None = None, kinematics: Kinematics | None = None, *,
                 sharp: SharpGP2Y0A21 | None = None, thermometer: MLX90614 | None = None,
                 noise: bool = True, thermometer_period: float = 0.0) -> None:
        self.scene = default_scene() if scene is None else scene
        self.kin = kinematics or Kinematics()
        self.sharp = sharp or SharpGP2Y0A21()
        self.thermometer = thermometer or MLX90614()
        self.noise = noise
        # the thermometer's own refresh (s): a board reads it every 50 ms, so a simulated one need not cast
        # its field of rays more often than that (0: at every reading)
        self.thermometer_period = float(thermometer_period)
        self._temperature: tuple[float, float] | None = None     # (time, degC)
        # load the compiled ray query now, in the thread that makes the world: the first one, in a board's
        # thread, took numba's compiler lock for some 0.1 s, or waited on it while the graph's first tick
        # compiled its own kernels, and the board's replies came late enough to time out
        self.scene.raycast(np.zeros(3), np.array([0.0, 0.0, 1.0]))

    @property
    def obstacles(self) -> list[Obstacle]:
        return self.scene.obstacles

    def reached(self, steps: Sequence[float]) -> tuple[np.ndarray, np.ndarray, bool, float]:
        """Tip, tip direction, contact and the fraction of the commanded bend reached."""
        theta, phi, arc = self.kin.bend(steps)
        c = 1.0
        contact = self.scene.segments_hit(self.kin.backbone(theta, phi, arc))
        if contact:
            lo, hi = 0.0, 1.0
            if self.scene.segments_hit(self.kin.backbone(0.0, phi, arc)):
                hi = 0.0                          # in contact even straight: stays there
            else:
                for _ in range(14):               # 1/16384 of the commanded bend
                    mid = 0.5 * (lo + hi)
                    if self.scene.segments_hit(self.kin.backbone(mid * theta, phi, arc)):
                        hi = mid
                    else:
                        lo = mid
                hi = lo
            c = hi
        t = c * theta
        return arc_position(t, phi, arc), arc_frame(t, phi)[:, 2], bool(contact), c

    def sense(self, steps: Sequence[float]) -> Reading:
        """The readings at axis positions ``steps`` (the reached pose's view)."""
        tip, direction, contact, c = self.reached(steps)
        d, _ = self.scene.raycast(tip, direction)
        distance = float(d[0])
        volts = float(self.sharp.volts(distance, noise=self.noise))
        reported = float(firmware_distance_mm(volts)) / 1000.0
        now = time.monotonic()
        if self._temperature is None or now - self._temperature[0] >= self.thermometer_period:
            self._temperature = (now, self.thermometer.object_temperature(self.scene, tip, direction, noise=self.noise))
        temp = self._temperature[1]
        return Reading(distance, volts, reported, temp, self.scene.ambient, tip, direction, contact, c)


def default_obstacles() -> list[Obstacle]:
    """A 1 m square plate, 20 mm thick, its underside 0.45 m above the base (no temperature)."""
    import trimesh
    plate = trimesh.creation.box((1.0, 1.0, 0.02))
    plate.apply_translation([0, 0, 0.46])
    return [(plate, None)]


def load_obstacle(spec: str) -> Obstacle:
    """``MESH`` or ``MESH@TEMP`` (a mesh file trimesh can read; TEMP in degC makes it a warm target)."""
    import trimesh
    path, _, temp = spec.partition("@")
    mesh = trimesh.load(path, force="mesh")
    return mesh, (float(temp) if temp else None)


@dataclass(frozen=True, eq=False)
class SensorView:
    """What the IR sensor sees, for viewers: the ray from the tip (the host's model of the arm, from
    the reported axis positions) to the distance measured, and the obstacles of a simulated world.

    Compared by identity (``eq=False``): a new reading is a new value.
    """

    kinematics: Kinematics
    positions: tuple[int, ...]
    distance: float
    obstacles: tuple[Obstacle, ...] = ()

    def flowgraph_preview(self) -> dict[str, Any]:
        """Rays, meshes and the tip as a point (``flowgraph studio``'s viewport), metres, base frame."""
        tip, direction = self.kinematics.tip(self.positions)
        rays = []
        if math.isfinite(self.distance) and self.distance > 0:
            rays.append({"from": tip.tolist(), "to": (tip + self.distance * direction).tolist()})
        meshes = [mesh_preview(mesh) for mesh, _ in self.obstacles]
        return {"points": [tip.tolist()], "segments": [], "fixed": [], "plates": [], "rays": rays,
                "meshes": meshes, "value_name": None, "units": ""}
