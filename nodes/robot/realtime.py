"""``kinematics.realtime_ik``: inverse kinematics that answers within a tick, refined by the physics.

Design
------
A live loop cannot wait for the physics IK (5 to 500 ms a target).  This node answers every
tick from the robot's :class:`~flowgraph_nodes.robot.surrogate.IKSurrogate` (the physics
tabulated over the workspace, cached on disk; built once per robot value, with a progress bar
on stderr), in well under a millisecond, and hands the same target to a :class:`PhysicsRefiner`:
one worker process running the physics IK on the latest target asked (older ones are dropped),
warm-started from the answer just given (a process: the solver's compiled kernels hold the GIL).  The tick never waits for it; it uses the freshest
physics answer there is:

* the physics answer for this very target: it is output as it is (``source = physics``);
* one for a target within a ring spacing: its difference from the surrogate there corrects the
  surrogate here, weighted down linearly with the distance (``corrected``), so the bias of the
  interpolation near a slack tendon is taken out while the target moves slowly;
* none: the surrogate alone (``surrogate``), within its measured error (``error_bound``).

When a physics answer arrives for a target that holds still, ``tick()`` expires the node, so
the command converges to the physics IK's within one solve.  ``refine: wait`` solves the
physics in the tick instead (deterministic, for offline runs and tests); ``off`` never does.
"""
from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np

from flowgraph.node import Input, Node, Output, Param
from flowgraph.worker import start_worker, stop_worker

from ..core.progress import Progress
from .equilibrium import RobotSolver
from .ik import inverse
from .model import TendonRobot
from .surrogate import IKSurrogate, SurrogateSettings, load_or_build

__all__ = ["PhysicsRefiner", "RealtimeIK"]


def _physics_worker(conn: Any, robot: TendonRobot, tolerance: float, max_iterations: int) -> None:
    """The refiner's process: solve each target received, answer with the commands; stop on None or EOF."""
    solver = RobotSolver(robot)
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):         # the host went away
            return
        if job is None:
            return
        target, start = job
        t0 = time.perf_counter()
        try:
            res = inverse(solver, angles=[math.radians(target[0]), math.radians(target[1])], start=start,
                          angle_tolerance=tolerance, max_iterations=max_iterations)
            reply = (target, res.dL, res.state.tendon_strains, bool(res.reachable), time.perf_counter() - t0, "")
        except Exception as exc:             # reported on the node; the worker goes on
            reply = (target, None, None, False, time.perf_counter() - t0, f"{type(exc).__name__}: {exc}")
        try:
            conn.send(reply)
        except (EOFError, OSError):
            return


class PhysicsRefiner:
    """The physics IK of the latest target asked, in a worker process: asked and read without waiting.

    A process, not a thread: the solver's compiled kernels hold the GIL for tens of milliseconds,
    which would stall the tick.  At most one target is in flight; a newer one asked meanwhile
    replaces the one waiting, and goes out when the answer comes in.
    """

    def __init__(self, robot: TendonRobot, angle_tolerance: float, max_iterations: int = 30):
        # at a lower priority than the loop's process: on a busy machine the tick comes first
        self._conn, self._process = start_worker(f"{__name__}:_physics_worker", robot, angle_tolerance,
                                                 max_iterations, nice=10)
        self._in_flight: tuple[float, float] | None = None
        self._waiting: tuple[tuple[float, float], np.ndarray] | None = None
        self._answer: tuple[tuple[float, float], np.ndarray, np.ndarray, bool, int] | None = None
        self.failure = ""                            # the last solve's exception, if any
        self.solves = 0
        self.busy_seconds = 0.0

    def ask(self, target: tuple[float, float], start: np.ndarray) -> None:
        """Solve ``target`` (deg) next, from ``start``; replaces any target not yet sent."""
        if self._answer is not None and self._answer[0] == target:
            return                                   # solved already
        self._waiting = (target, np.array(start, float))
        self._pump()

    def answer(self) -> tuple[tuple[float, float], np.ndarray, np.ndarray, bool, int] | None:
        """``(target, dL, tendon strains, reachable, number)`` of the latest physics answer, or None yet."""
        self._pump()
        return self._answer

    def _pump(self) -> None:
        try:
            while self._in_flight is not None and self._conn.poll():
                target, dL, strains, ok, seconds, failure = self._conn.recv()
                self._in_flight = None
                self.busy_seconds += seconds
                if failure:
                    self.failure = failure
                else:
                    self.solves += 1
                    self._answer = (target, dL, strains, ok, self.solves)
            if self._in_flight is None and self._waiting is not None:
                job, self._waiting = self._waiting, None
                if self._answer is None or self._answer[0] != job[0]:
                    self._conn.send(job)
                    self._in_flight = job[0]
        except (EOFError, OSError, BrokenPipeError):
            self.failure = "the physics worker process ended"

    def close(self, timeout: float = 0.5) -> None:
        """Stop the worker: it ends after the solve in hand, or is terminated after ``timeout`` s."""
        stop_worker(self._conn, self._process, timeout)


class RealtimeIK(Node):
    """Inverse kinematics for a live loop: an answer every tick, refined by the physics in the background.

    Give ``alpha`` and ``beta`` (deg).  The answer comes from the robot's IK surrogate (the physics
    IK tabulated over a disc of tilt ``max_tilt``, cached on disk; its measured error is reported)
    and is corrected by the physics IK running in a worker process on the latest target; once the
    target holds still the command is the physics IK's own.  See ``source`` and ``error_bound``.
    """

    type_name = "kinematics.realtime_ik"
    robot = Input(type=TendonRobot, doc="the robot (kinematics.robot)")
    alpha = Input(unit="deg", doc="target yaw")
    beta = Input(unit="deg", doc="target pitch")
    max_tilt = Param(20.0, type=float, unit="deg", doc="the workspace tabulated: targets up to this tilt")
    rings = Param(6, type=int, doc="rings of physics samples around the centre")
    directions = Param(12, type=int, doc="physics samples on the outer ring")
    checks = Param(24, type=int, doc="targets between the samples where the surrogate's error is measured")
    angle_tolerance = Param(0.05, type=float, unit="deg", doc="the physics IK's tolerance")
    max_error = Param(2.0, type=float, unit="deg", doc="refuse a surrogate whose measured error is larger")
    refine = Param("background", type=str, choices=("background", "wait", "off"),
                   doc="background: physics in a worker process; wait: in the tick (deterministic); off: never")
    cache = Param(True, type=bool, doc="keep surrogates on disk (by a hash of the robot)")

    dL = Output(type=np.ndarray, unit="m", doc="tendon commands (from the form-found rest lengths: for actuator.winder)")
    bend = Output(type=np.ndarray, unit="m", doc="dL relative to the stiffness state's neutral command")
    target_alpha = Output(type=float, unit="deg", doc="the yaw commanded (a target beyond max_tilt: its edge)")
    target_beta = Output(type=float, unit="deg", doc="the pitch commanded")
    tendon_strains = Output(type=np.ndarray, doc="eps = dL / L of each tendon path at the commanded pose (vs form-found)")
    reachable = Output(type=bool, doc="the target is inside the workspace and the physics reaches it")
    source = Output(type=str, doc="physics, corrected (surrogate + the nearby physics answer) or surrogate")
    error_bound = Output(type=float, unit="deg", doc="the pose error to expect: the surrogate's measured one, "
                                                     "or the physics tolerance")
    physics_solves = Output(type=int, doc="physics IK solves so far (worker or tick)")
    report = Output(type=str, doc="the surrogate: samples, measured error")

    def setup(self) -> None:
        p = self.params
        self.settings = SurrogateSettings(max_tilt=p["max_tilt"], rings=p["rings"], directions=p["directions"],
                                          checks=p["checks"], angle_tolerance=p["angle_tolerance"])
        self._robot: TendonRobot | None = None
        self._surrogate: IKSurrogate | None = None
        self._refiner: PhysicsRefiner | None = None
        self._solver: RobotSolver | None = None     # refine: wait
        self._seen = 0                               # the number of the physics answer last used
        self._delta: tuple[int, np.ndarray] | None = None   # (answer number, physics - table there)
        self._target: tuple[float, float] | None = None
        self._solves = 0

    # -- the robot's surrogate and refiner ----------------------------------------------------------
    def _prepare(self, robot: Any) -> IKSurrogate:
        if not isinstance(robot, TendonRobot):
            raise ValueError(f"input 'robot': expected a robot from kinematics.robot, got {type(robot).__name__}")
        if robot is self._robot and self._surrogate is not None:
            return self._surrogate
        self._close_refiner()
        bar: Progress | None = None

        def progress(done: int, total: int) -> None:
            nonlocal bar
            if bar is None:
                bar = Progress(total, f"{self.id}: IK table")
                if not bar.enabled:          # a log, not a terminal: one line before, one after
                    sys.stderr.write(f"{self.id}: building the IK table of this robot ({total} physics solves; "
                                     f"cached for the next run)\n")
            bar.update()

        t0 = time.perf_counter()
        sur, cached = load_or_build(robot, self.settings, progress, cache=self.params["cache"])
        if bar is not None:
            bar.close()
            if not bar.enabled:
                sys.stderr.write(f"{self.id}: {sur.report()} ({time.perf_counter() - t0:.1f} s)\n")
        if not math.isfinite(sur.max_error) or sur.max_error > self.params["max_error"]:
            raise ValueError(f"{sur.report()}: worse than max_error {self.params['max_error']:g} deg "
                             f"(more rings or directions, or a smaller max_tilt)")
        self._robot, self._surrogate, self._seen, self._delta = robot, sur, 0, None
        tol = math.radians(self.params["angle_tolerance"])
        if self.params["refine"] == "background":
            self._refiner = PhysicsRefiner(robot, tol)
        elif self.params["refine"] == "wait":
            self._solver = RobotSolver(robot)
        return sur

    def _correction(self, number: int, ans: tuple) -> np.ndarray:
        """The physics answer minus the table at its target, [dL..., strains...]: once per answer, not per tick."""
        if self._delta is None or self._delta[0] != number:
            (pa, pb), p_dL, p_strains = ans[0], ans[1], ans[2]
            self._delta = (number, np.concatenate([p_dL, p_strains]) - self._surrogate.query(pa, pb)[0])
        return self._delta[1]

    def _close_refiner(self) -> None:
        if self._refiner is not None:
            self._refiner.close()
            self._refiner = None
        self._solver = None

    def close(self) -> None:
        self._close_refiner()

    # -- every tick --------------------------------------------------------------------------------
    def tick(self, dt: float) -> bool:
        """Expire when a physics answer arrived that the last output has not used."""
        ref = self._refiner
        if ref is None:
            return False
        ans = ref.answer()
        return ans is not None and ans[4] != self._seen

    def compute(self, robot: Any, alpha: Any, beta: Any) -> dict[str, Any]:
        sur = self._prepare(robot)
        if alpha is None or beta is None:
            raise ValueError("input 'alpha': give both alpha and beta (deg)")
        a, b = float(alpha), float(beta)
        if not (math.isfinite(a) and math.isfinite(b)):
            raise ValueError(f"input 'alpha'/'beta': target angles must be finite numbers, got ({a}, {b})")
        values, inside, reached = sur.query(a, b)
        T = sur.tendons
        dL, strains = values[:T], values[T:]
        r = math.hypot(a, b)
        target = (a, b) if inside else (a * sur.settings.max_tilt / r, b * sur.settings.max_tilt / r)
        source, bound = "surrogate", sur.max_error
        tol = self.params["angle_tolerance"]
        if self._solver is not None:                                   # refine: wait
            res = inverse(self._solver, angles=[math.radians(target[0]), math.radians(target[1])], start=dL,
                          angle_tolerance=math.radians(tol))
            self._solves += 1
            dL, strains, reached = res.dL, res.state.tendon_strains, inside and res.reachable
            source, bound = "physics", tol
        elif self._refiner is not None:
            ans = self._refiner.answer()
            if self._refiner.failure:
                self.warn(f"physics refinement failed: {self._refiner.failure}")
                self._refiner.failure = ""
            if ans is not None:
                (pa, pb), p_dL, p_strains, p_ok, number = ans
                self._seen = number
                d = math.hypot(pa - target[0], pb - target[1])
                radius = sur.settings.max_tilt / sur.settings.rings
                if d <= 1e-12:
                    dL, strains, reached = p_dL, p_strains, inside and p_ok
                    source, bound = "physics", tol
                elif d < radius:
                    weight = 1.0 - d / radius
                    delta = self._correction(number, ans)
                    dL = dL + weight * delta[:T]
                    strains = strains + weight * delta[T:]
                    source = "corrected"
            if source != "physics":
                self._refiner.ask(target, dL)
            self._solves = self._refiner.solves
        dL = np.clip(dL, *robot.travel)
        reachable = bool(inside and reached)
        if not inside:
            self.warn(f"target tilt {r:.2f} deg is beyond the workspace tabulated (max_tilt {sur.settings.max_tilt:g} "
                      f"deg): commanding its edge")
        elif not reachable:
            self.warn(f"target ({a:.2f}, {b:.2f}) deg is beyond the robot's reach: commanding the nearest pose")
        return {"dL": dL, "bend": dL - robot.neutral, "target_alpha": target[0], "target_beta": target[1],
                "tendon_strains": strains, "reachable": reachable, "source": source,
                "error_bound": float(bound), "physics_solves": self._solves, "report": sur.report()}
