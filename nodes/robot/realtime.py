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
the command converges to the physics IK's within one solve.

A new robot mid-run (a stiffness state changed: ``flowgraph studio``'s pretension slider) must
not stall the tick on a table of a few hundred solves either: its table comes from the disk
cache if it is there; else the tick answers from the previous table, its commands shifted by
the change of the neutral command (``source = shifted``, with a warning), the refiner restarted
for the new robot corrects it, and the new robot's own table is built in a worker process once
the robot has held still for ``settle`` seconds (so a dragged slider builds one table, not one
per value), then used.  ``pose`` is the robot at the latest physics answer, for previews.  ``refine: wait`` solves the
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

from flowgraph.progress import Progress
from .equilibrium import RobotSolver
from .ik import inverse
from .model import PosedRobot, TendonRobot
from .surrogate import IKSurrogate, SurrogateSettings, cached, load_or_build

__all__ = ["PhysicsRefiner", "RealtimeIK", "TableBuilder"]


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
            reply = (target, res.dL, res.state.tendon_strains, bool(res.reachable), time.perf_counter() - t0, "",
                     res.state.points)
        except Exception as exc:             # reported on the node; the worker goes on
            reply = (target, None, None, False, time.perf_counter() - t0, f"{type(exc).__name__}: {exc}", None)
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
        self._answer: tuple[tuple[float, float], np.ndarray, np.ndarray, bool, int, np.ndarray] | None = None
        self.failure = ""                            # the last solve's exception, if any
        self.solves = 0
        self.busy_seconds = 0.0

    def ask(self, target: tuple[float, float], start: np.ndarray) -> None:
        """Solve ``target`` (deg) next, from ``start``; replaces any target not yet sent."""
        if self._answer is not None and self._answer[0] == target:
            return                                   # solved already
        self._waiting = (target, np.array(start, float))
        self._pump()

    def answer(self) -> tuple[tuple[float, float], np.ndarray, np.ndarray, bool, int, np.ndarray] | None:
        """``(target, dL, tendon strains, reachable, number, points)`` of the latest physics answer, or None yet."""
        self._pump()
        return self._answer

    def _pump(self) -> None:
        try:
            while self._in_flight is not None and self._conn.poll():
                target, dL, strains, ok, seconds, failure, points = self._conn.recv()
                self._in_flight = None
                self.busy_seconds += seconds
                if failure:
                    self.failure = failure
                else:
                    self.solves += 1
                    self._answer = (target, dL, strains, ok, self.solves, points)
            if self._in_flight is None and self._waiting is not None:
                job, self._waiting = self._waiting, None
                if self._answer is None or self._answer[0] != job[0]:
                    self._conn.send(job)
                    self._in_flight = job[0]
        except (EOFError, OSError, BrokenPipeError):
            self.failure = "the physics worker process ended"

    def close(self, timeout: float = 0.5, wait: bool = True) -> None:
        """Stop the worker: it ends after the solve in hand, or is terminated after ``timeout`` s
        (``wait=False``: terminated now, without blocking)."""
        stop_worker(self._conn, self._process, timeout, wait)


def _table_worker(conn: Any, robot: TendonRobot, settings: SurrogateSettings, cache: bool) -> None:
    """A table builder's process: the robot's surrogate (stored in the cache), sent as its arrays."""
    try:
        sur, _ = load_or_build(robot, settings, None, cache=cache)
        reply: Any = (sur.samples, sur.dL, sur.strains, sur.reached, sur.max_error, sur.rms_error, sur.key)
    except Exception as exc:
        reply = f"{type(exc).__name__}: {exc}"
    try:
        conn.send(reply)
        conn.recv()                          # None, or EOF when the host goes
    except (EOFError, OSError):
        return


class TableBuilder:
    """The IK table of a robot met mid-run (a new stiffness state), built in a worker process at a
    lower priority: polled by the tick, never waited for."""

    def __init__(self, robot: TendonRobot, settings: SurrogateSettings, cache: bool):
        self.robot, self.settings = robot, settings
        self._conn, self._process = start_worker(f"{__name__}:_table_worker", robot, settings, cache, nice=10)
        self.failure = ""

    def result(self) -> IKSurrogate | None:
        """The table once it is built, else None (``failure`` says if it never will be)."""
        try:
            if self.failure or not self._conn.poll():
                return None
            reply = self._conn.recv()
        except (EOFError, OSError):
            self.failure = "the IK table's worker process ended"
            return None
        if isinstance(reply, str):
            self.failure = reply
            return None
        return IKSurrogate(self.settings, *reply)

    def close(self) -> None:
        stop_worker(self._conn, self._process, wait=False)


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
    settle = Param(1.0, type=float, unit="s", doc="a robot met mid-run (refine: background) gets its own table "
                                                   "once it has not changed for this long")

    dL = Output(type=np.ndarray, unit="m", doc="tendon commands (from the form-found rest lengths: for actuator.winder)")
    bend = Output(type=np.ndarray, unit="m", doc="dL relative to the stiffness state's neutral command")
    target_alpha = Output(type=float, unit="deg", doc="the yaw commanded (a target beyond max_tilt: its edge)")
    target_beta = Output(type=float, unit="deg", doc="the pitch commanded")
    tendon_strains = Output(type=np.ndarray, doc="eps = dL / L of each tendon path at the commanded pose (vs form-found)")
    reachable = Output(type=bool, doc="the target is inside the workspace and the physics reaches it")
    source = Output(type=str, doc="physics, corrected (surrogate + the nearby physics answer), surrogate, or "
                                  "shifted (another robot's table, while this one's is built)")
    error_bound = Output(type=float, unit="deg", doc="the pose error to expect: the surrogate's measured one, "
                                                     "or the physics tolerance")
    physics_solves = Output(type=int, doc="physics IK solves so far (worker or tick)")
    report = Output(type=str, doc="the surrogate: samples, measured error")
    pose = Output(type=PosedRobot, doc="the robot at the latest physics answer (its neutral equilibrium before "
                                       "the first): for previews")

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
        self._table_robot: TendonRobot | None = None     # the robot the surrogate was built for
        self._shift: np.ndarray | None = None            # added to its dL while that is another robot
        self._builder: TableBuilder | None = None
        self._changed_at = 0.0                           # when the robot last changed mid-run
        self._posed: PosedRobot | None = None

    # -- the robot's surrogate and refiner ----------------------------------------------------------
    def _prepare(self, robot: Any) -> IKSurrogate:
        if not isinstance(robot, TendonRobot):
            raise ValueError(f"input 'robot': expected a robot from kinematics.robot, got {type(robot).__name__}")
        if robot is self._robot and self._surrogate is not None:
            return self._surrogate
        if self._surrogate is not None and self.params["refine"] == "background":
            return self._change_robot(robot)
        self._close_refiner()
        bar: Progress | None = None

        def progress(done: int, total: int) -> None:
            nonlocal bar
            if bar is None:
                bar = Progress(total, f"{self.id}: IK table")
                if not bar.tty:          # a log, not a terminal: say what this is, and the result after
                    sys.stderr.write(f"{self.id}: building the IK table of this robot ({total} physics solves; "
                                     f"cached for the next run)\n")
            bar.update()

        t0 = time.perf_counter()
        sur, cached = load_or_build(robot, self.settings, progress, cache=self.params["cache"])
        if bar is not None:
            bar.close()
            if not bar.tty:
                sys.stderr.write(f"{self.id}: {sur.report()} ({time.perf_counter() - t0:.1f} s)\n")
        self._check_table(sur)
        self._use(robot, sur)
        if self.params["refine"] == "background":
            self._start_refiner(robot)
        elif self.params["refine"] == "wait":
            self._solver = RobotSolver(robot)
        return sur

    def _good_enough(self, sur: IKSurrogate) -> bool:
        """The table's measured error is within ``max_error``."""
        return math.isfinite(sur.max_error) and sur.max_error <= self.params["max_error"]

    def _check_table(self, sur: IKSurrogate) -> None:
        if not self._good_enough(sur):
            raise ValueError(f"{sur.report()}: worse than max_error {self.params['max_error']:g} deg "
                             f"(more rings or directions, or a smaller max_tilt)")

    def _use(self, robot: TendonRobot, sur: IKSurrogate) -> None:
        """Answer from ``sur``, built for ``robot``, from now on."""
        self._robot, self._table_robot, self._surrogate, self._shift = robot, robot, sur, None
        self._delta = None
        self._close_builder()

    def _start_refiner(self, robot: TendonRobot) -> None:
        if self._refiner is not None:
            self._refiner.close(wait=False)     # its solve in hand is for another robot: drop it
        self._refiner = PhysicsRefiner(robot, math.radians(self.params["angle_tolerance"]))
        self._seen, self._delta = 0, None

    def _change_robot(self, robot: TendonRobot) -> IKSurrogate:
        """A new robot mid-run (a stiffness state changed, a slider dragged): the tick must not stall.

        Its table from the disk cache if there is one; else the current table, its commands shifted
        by the change of the neutral command (the pretension), while the physics refiner (restarted
        for the new robot) corrects it near the target; the new robot's own table is built in a
        worker process once the robot has held still for ``settle`` seconds, and used when it comes.
        """
        self._start_refiner(robot)
        self._posed = None
        found = cached(robot, self.settings) if self.params["cache"] else None
        if found is not None and self._good_enough(found):
            self._use(robot, found)
            return found
        self._close_builder()
        self._robot = robot
        self._shift = robot.neutral - self._table_robot.neutral
        self._changed_at = time.monotonic()
        return self._surrogate

    def _close_builder(self) -> None:
        if self._builder is not None:
            self._builder.close()
            self._builder = None

    def _table(self, alpha: float, beta: float) -> tuple[np.ndarray, bool, bool]:
        """The surrogate's ``[dL..., strains...]`` at a target, shifted while it is another robot's."""
        values, inside, reached = self._surrogate.query(alpha, beta)
        if self._shift is not None:
            values = values.copy()
            values[:len(self._shift)] += self._shift
        return values, inside, reached

    def _correction(self, number: int, ans: tuple) -> np.ndarray:
        """The physics answer minus the table at its target, [dL..., strains...]: once per answer, not per tick."""
        if self._delta is None or self._delta[0] != number:
            (pa, pb), p_dL, p_strains = ans[0], ans[1], ans[2]
            self._delta = (number, np.concatenate([p_dL, p_strains]) - self._table(pa, pb)[0])
        return self._delta[1]

    def _close_refiner(self) -> None:
        if self._refiner is not None:
            self._refiner.close()
            self._refiner = None
        self._solver = None

    def close(self) -> None:
        self._close_refiner()
        self._close_builder()

    # -- every tick --------------------------------------------------------------------------------
    def tick(self, dt: float) -> bool:
        """Expire when a physics answer arrived that the last output has not used, or the table of a
        robot met mid-run (start building it once that robot has held still for ``settle`` s)."""
        if self._shift is not None:
            if self._builder is None and time.monotonic() - self._changed_at >= self.params["settle"]:
                self._builder = TableBuilder(self._robot, self.settings, self.params["cache"])
            if self._builder is not None:
                sur = self._builder.result()
                if sur is not None:
                    if self._good_enough(sur):
                        self._use(self._robot, sur)
                        return True
                    self._builder.failure = f"{sur.report()}: worse than max_error {self.params['max_error']:g} deg"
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
        values, inside, reached = self._table(a, b)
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
                (pa, pb), p_dL, p_strains, p_ok, number, points = ans
                if number != self._seen or self._posed is None:
                    self._posed = PosedRobot(robot, points, p_strains)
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
        if self._shift is not None:
            building = self._builder is not None and not self._builder.failure
            self.warn("a new robot (stiffness state) mid-run: answering from the previous one's IK table shifted by "
                      "the change of its neutral command, corrected by the physics; "
                      + ("its own table is being built in the background" if building else
                         f"its own table is built once it holds still for {self.params['settle']:g} s"
                         if self._builder is None else f"its own table failed: {self._builder.failure}"))
            source = "shifted" if source == "surrogate" else source
        if self._posed is None or self._posed.robot is not robot:
            self._posed = PosedRobot(robot, robot.neutral_points if robot.neutral_points is not None
                                     else robot.structure.positions)
        if not inside:
            self.warn(f"target tilt {r:.2f} deg is beyond the workspace tabulated (max_tilt {sur.settings.max_tilt:g} "
                      f"deg): commanding its edge")
        elif not reachable:
            self.warn(f"target ({a:.2f}, {b:.2f}) deg is beyond the robot's reach: commanding the nearest pose")
        return {"dL": dL, "bend": dL - robot.neutral, "target_alpha": target[0], "target_beta": target[1],
                "tendon_strains": strains, "reachable": reachable, "source": source,
                "error_bound": float(bound), "physics_solves": self._solves, "report": sur.report(),
                "pose": self._posed}
