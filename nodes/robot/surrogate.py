"""A bounded-time stand-in for the physics IK: the physics tabulated over the workspace, interpolated.

Design
------
The physics IK (:mod:`.ik`) answers in 5 to 500 ms, depending on the robot and the step; a
controller ticking at 50 Hz has 20 ms for everything.  So, once per robot value (one stiffness
state), :func:`build` runs the physics IK over a polar grid of orientation targets, a disc of
tilt ``max_tilt`` in (alpha, beta): the centre, then ``rings`` rings (the outer one circumscribing
the disc), each target warm-started from the nearest one already solved.  The tendon commands
are interpolated piecewise cubically (Clough-Tocher on the Delaunay triangulation of the
samples: C1, exact at the samples, about 50 us a query).

Its error is *measured*, not assumed: at ``checks`` targets spread over the disc between the
samples (a golden-angle spiral), the forward physics of the interpolated command is compared
with the target, and the largest and the rms pose errors (deg) are kept on the surrogate, for
the node to report and to refuse a surrogate worse than asked.

A surrogate is a value (immutable).  It is cached on disk by a hash of the robot (its pickle:
structure, goals, tendons, stiffness state, limits) and of the settings, as
``ik/<sha256>.npz`` in the cache folder of :func:`~flowgraph_nodes.solver.drivers.cache_dir`, so
the next run of the same robot starts at once; a damaged or foreign file is rebuilt.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import pickle
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from scipy.interpolate import CloughTocher2DInterpolator

from flowgraph.atomic import atomic_path

from ..solver.drivers import cache_dir
from .equilibrium import RobotSolver
from .ik import inverse
from .model import TendonRobot

__all__ = ["IKSurrogate", "SurrogateSettings", "build", "cached", "load_or_build", "surrogate_key"]

_FORMAT = 1   # bump when the file layout or the build changes meaning


@dataclass(frozen=True)
class SurrogateSettings:
    """How densely the workspace is tabulated and checked."""

    max_tilt: float = 20.0        # deg: the disc of (alpha, beta) targets covered
    rings: int = 6                # rings of targets around the centre
    directions: int = 12          # targets on the outer ring (inner rings proportionally fewer, at least 6)
    checks: int = 24              # targets between the samples where the error is measured
    angle_tolerance: float = 0.05  # deg: the physics IK's tolerance at the samples

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_tilt) and 0 < self.max_tilt < 90):
            raise ValueError(f"max_tilt must be between 0 and 90 deg, got {self.max_tilt}")
        if self.rings < 1 or self.directions < 6 or self.checks < 1:
            raise ValueError("rings must be >= 1, directions >= 6 and checks >= 1")

    def grid(self) -> np.ndarray:
        """The (alpha, beta) targets, deg: the centre, then ring by ring."""
        pts = [(0.0, 0.0)]
        outer = max(6, self.directions)
        # the outer ring circumscribes the disc, so every target of tilt <= max_tilt is inside the hull
        scale = self.max_tilt / math.cos(math.pi / outer)
        for k in range(1, self.rings + 1):
            n = max(6, round(outer * k / self.rings))
            r = scale * k / self.rings
            phase = 0.5 * (k % 2) * 2 * math.pi / n        # stagger the rings: better triangles
            pts += [(r * math.cos(phase + 2 * math.pi * j / n), r * math.sin(phase + 2 * math.pi * j / n))
                    for j in range(n)]
        return np.array(pts)

    def check_points(self) -> np.ndarray:
        """Targets spread evenly over the disc (a golden-angle spiral), deg."""
        i = np.arange(self.checks) + 0.5
        r = self.max_tilt * np.sqrt(i / self.checks)
        phi = i * math.pi * (3 - math.sqrt(5))
        return np.column_stack([r * np.cos(phi), r * np.sin(phi)])


class IKSurrogate:
    """Tendon commands for orientation targets, interpolated from physics IK samples."""

    def __init__(self, settings: SurrogateSettings, samples: np.ndarray, dL: np.ndarray, strains: np.ndarray,
                 reached: np.ndarray, max_error: float, rms_error: float, key: str = ""):
        self.settings = settings
        self.samples = np.array(samples, float)
        self.dL = np.array(dL, float)
        self.strains = np.array(strains, float)    # the tendons' strains at the samples' equilibria
        self.reached = np.array(reached, bool)
        self.max_error = float(max_error)      # deg, at the check points (forward physics vs target)
        self.rms_error = float(rms_error)
        self.key = key
        for a in (self.samples, self.dL, self.strains, self.reached):
            a.setflags(write=False)
        self._interp = CloughTocher2DInterpolator(self.samples, np.hstack([self.dL, self.strains]))
        self._tri = self._interp.tri

    @property
    def tendons(self) -> int:
        return self.dL.shape[1]

    def command(self, alpha: float, beta: float) -> tuple[np.ndarray, bool, bool]:
        """``(dL, inside, reached)`` for a target (deg).

        A target beyond ``max_tilt`` is taken radially back to the disc's edge (``inside``
        false); ``reached`` says whether the physics reached every sample it is interpolated from.
        """
        values, inside, reached = self.query(alpha, beta)
        return values[:self.tendons], inside, reached

    def query(self, alpha: float, beta: float) -> tuple[np.ndarray, bool, bool]:
        """Like :meth:`command`, with the tendon strains after the commands: ``[dL..., strains...]``."""
        r = math.hypot(alpha, beta)
        limit = self.settings.max_tilt
        inside = r <= limit
        if not inside:
            alpha, beta = alpha * limit / r, beta * limit / r
        q = np.array([[alpha, beta]])
        values = self._interp(q)[0]
        simplex = int(self._tri.find_simplex(q)[0])
        reached = simplex >= 0 and bool(self.reached[self._tri.simplices[simplex]].all())
        return values, inside, reached

    def report(self) -> str:
        s = self.settings
        return (f"IK surrogate: {len(self.samples)} physics samples over tilt <= {s.max_tilt:g} deg; pose error at "
                f"{s.checks} check points: max {self.max_error:.3f} deg, rms {self.rms_error:.3f} deg"
                + ("" if self.reached.all() else f"; {int((~self.reached).sum())} samples beyond the robot's reach"))

    # -- on disk ---------------------------------------------------------------------------------
    def save(self, path: Path) -> None:
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:   # written whole, then renamed: never a half file
            np.savez(fh, samples=self.samples, dL=self.dL, strains=self.strains, reached=self.reached,
                     errors=np.array([self.max_error, self.rms_error]),
                     meta=np.array(json.dumps({"format": _FORMAT, "key": self.key, "settings": asdict(self.settings)})))

    @classmethod
    def load(cls, path: Path, key: str, settings: SurrogateSettings) -> "IKSurrogate | None":
        """The surrogate stored at ``path`` if it is whole and is this key's, else None."""
        try:
            with np.load(path, allow_pickle=False) as f:
                meta = json.loads(str(f["meta"]))
                if meta.get("format") != _FORMAT or meta.get("key") != key:
                    return None
                errors = f["errors"]
                return cls(settings, f["samples"], f["dL"], f["strains"], f["reached"], errors[0], errors[1], key)
        except (OSError, ValueError, KeyError, json.JSONDecodeError):
            return None


def surrogate_key(robot: TendonRobot, settings: SurrogateSettings) -> str:
    """A hash of everything the surrogate depends on: the robot value and the settings."""
    h = hashlib.sha256()
    h.update(pickle.dumps(robot, protocol=4))
    h.update(json.dumps({"format": _FORMAT, **asdict(settings)}, sort_keys=True).encode())
    return h.hexdigest()


Progress = Callable[[int, int], None]


def build(robot: TendonRobot, settings: SurrogateSettings = SurrogateSettings(),
          progress: Progress | None = None) -> IKSurrogate:
    """Run the physics IK over the grid, then measure the interpolant's error at the check points."""
    grid = settings.grid()
    checks = settings.check_points()
    total = len(grid) + len(checks)
    solver = RobotSolver(robot)
    dL = np.zeros((len(grid), robot.tendon_count))
    strains = np.zeros_like(dL)
    reached = np.zeros(len(grid), bool)
    tol = math.radians(settings.angle_tolerance)
    for i, (a, b) in enumerate(grid):
        start = None
        if i:   # warm: from the nearest target already solved
            j = int(np.argmin(np.hypot(*(grid[:i] - (a, b)).T)))
            start = dL[j]
        res = inverse(solver, angles=[math.radians(a), math.radians(b)], start=start, angle_tolerance=tol)
        dL[i], strains[i], reached[i] = res.dL, res.state.tendon_strains, res.reachable
        if progress is not None:
            progress(i + 1, total)
    sur = IKSurrogate(settings, grid, dL, strains, reached, 0.0, 0.0, surrogate_key(robot, settings))
    errors = []
    for k, (a, b) in enumerate(checks):
        command, _, ok = sur.command(a, b)
        if ok:   # only where the physics reached: beyond the robot's reach there is no target to meet
            q = solver.solve(command).pose
            errors.append(math.degrees(math.hypot(q.alpha - math.radians(a), q.beta - math.radians(b))))
        if progress is not None:
            progress(len(grid) + k + 1, total)
    e = np.array(errors) if errors else np.array([math.nan])
    return IKSurrogate(settings, grid, dL, strains, reached, float(e.max()), float(np.sqrt(np.mean(e ** 2))), sur.key)


def _cache_path(key: str) -> Path:
    return cache_dir() / "ik" / f"{key}.npz"


def cached(robot: TendonRobot, settings: SurrogateSettings = SurrogateSettings()) -> IKSurrogate | None:
    """The robot's surrogate from the disk cache, or None (nothing is built)."""
    key = surrogate_key(robot, settings)
    path = _cache_path(key)
    return IKSurrogate.load(path, key, settings) if path.exists() else None


def load_or_build(robot: TendonRobot, settings: SurrogateSettings = SurrogateSettings(),
                  progress: Progress | None = None, cache: bool = True) -> tuple[IKSurrogate, bool]:
    """The robot's surrogate from the disk cache, else built (and stored); and whether it was cached."""
    if cache:
        found = cached(robot, settings)
        if found is not None:
            return found, True
    key = surrogate_key(robot, settings)
    path = _cache_path(key)
    sur = build(robot, settings, progress)
    if cache:
        try:
            sur.save(path)
        except OSError:
            pass    # a read-only cache folder costs a rebuild next time, nothing else
    return sur, False
