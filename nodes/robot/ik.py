"""The simulated inverse kinematics: tendon commands whose relaxed pose reaches a target.

Design
------
:func:`inverse` first reaches the target by Levenberg-Marquardt steps on the Jacobian of a
:class:`~flowgraph_nodes.robot.equilibrium.RobotSolver`: the travel limits form an active set, a
tendon that carries nothing is one-sided (its slack is taken up first, it is never paid out to
push), and the cable strain limit is kept by backtracking.  An orientation target leaves one
tendon combination free; Newton steps along the solutions then bring the mean command to the
stiffness state's, and where that would need a tendon to push, that tendon's zero tension takes
the mean's place and the mean is made up by paying it out (it then carries nothing and moves
nothing).  It reports the residual error and whether the target was reached, and why not.

Each phase is a function of its own, in the order :func:`inverse` runs them:
:class:`_Target` (the validated target: the pose rows it matches, their weights, when it is
reached), :func:`_reach` (its steps: :func:`_take_up_slack`, :func:`_active_set_step`,
:func:`_backtrack`), :func:`_hold_mean` and :func:`_outcome` (the result and its message).  A
whole call runs with one BLAS thread (:func:`~flowgraph_nodes.solver.single_threaded_blas`):
its least-squares systems are 5 x 3 and its equilibria a few hundred rows.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..solver import single_threaded_blas
from .equilibrium import RobotSolver, RobotState

__all__ = ["IKResult", "inverse", "MEAN_TOLERANCE"]


@dataclass
class IKResult:
    """What the simulated inverse kinematics found."""

    dL: np.ndarray
    state: RobotState
    reachable: bool
    position_error: float          # m (NaN: no position target)
    angle_error: float             # rad (NaN: no orientation target)
    iterations: int
    solves: int
    limit: str                     # '' or what stopped it: a travel or strain limit, or no progress
    message: str


# An orientation target leaves one tendon combination free: it holds the stiffness state's mean
# command, to MEAN_TOLERANCE (m).
MEAN_TOLERANCE = 1e-7
_IDLE = 1e-9                   # a tension below this fraction of the largest counts as none


def _damped(A: np.ndarray, e: np.ndarray, lam: float) -> np.ndarray:
    """argmin |A x - e|^2 + lam^2 |x|^2 (a least-squares solve of the stacked system: no singular normal matrix)."""
    n = A.shape[1]
    if not n:
        return np.zeros(0)
    return np.linalg.lstsq(np.vstack([A, lam * np.eye(n)]), np.concatenate([e, np.zeros(n)]), rcond=None)[0]


def _idle(st: RobotState) -> np.ndarray:
    return st.tendon_tensions <= _IDLE * max(float(st.tendon_tensions.max()), 1e-300)


# ------------------------------------------------------------------------------------------ the target
class _Target:
    """A validated target: a position (m, base frame) and/or angles (alpha, beta; rad), with tolerances.

    ``rows`` are the pose vector's entries it matches and ``weights`` theirs: angle errors count
    as arc lengths at the tip (times the robot's height).
    """

    def __init__(self, position: Any, angles: Any, position_tolerance: float, angle_tolerance: float,
                 height: float):
        if position is None and angles is None:
            raise ValueError("input 'target': give a target position, or target angles (alpha, beta)")
        tp = None if position is None else np.asarray(position, float).reshape(-1)
        ta = None if angles is None else np.asarray(angles, float).reshape(-1)
        if tp is not None and (tp.shape != (3,) or not np.all(np.isfinite(tp))):
            raise ValueError(f"input 'target': expected a finite 3-vector (m), got {np.asarray(position).tolist()}")
        if ta is not None and (ta.shape != (2,) or not np.all(np.isfinite(ta))):
            raise ValueError(f"input 'angles': expected finite (alpha, beta), got {np.asarray(angles).tolist()}")
        self.position, self.angles = tp, ta
        self.position_tolerance, self.angle_tolerance = position_tolerance, angle_tolerance
        self.rows = ([0, 1, 2] if tp is not None else []) + ([3, 4] if ta is not None else [])
        self.goal = np.zeros(5)
        if tp is not None:
            self.goal[:3] = tp
        if ta is not None:
            self.goal[3:] = ta
        self.weights = np.array([1.0, 1.0, 1.0, height, height])[self.rows]

    def error(self, st: RobotState) -> np.ndarray:
        """The weighted pose error (goal - pose) over the matched rows."""
        return (self.goal - st.pose_vector)[self.rows] * self.weights

    def errors(self, st: RobotState) -> tuple[float, float]:
        """(position error m, angle error rad); NaN for what the target does not give."""
        q = st.pose_vector
        perr = float(np.linalg.norm(q[:3] - self.position)) if self.position is not None else math.nan
        aerr = float(np.linalg.norm(q[3:] - self.angles)) if self.angles is not None else math.nan
        return perr, aerr

    def done(self, st: RobotState) -> bool:
        """Reached: every given part within its tolerance, at a converged equilibrium."""
        perr, aerr = self.errors(st)
        ok = True
        if self.position is not None:
            ok &= perr <= self.position_tolerance
        if self.angles is not None:
            ok &= aerr <= self.angle_tolerance
        return bool(ok) and st.converged


# ----------------------------------------------------------------------------------------- 1. reach
def _take_up_slack(solver: RobotSolver, u: np.ndarray, st: RobotState) -> tuple[np.ndarray, RobotState, bool]:
    """Shorten every slack tendon to just taut (the same equilibrium), so that its pull-side column is seen."""
    robot = solver.robot
    taut_at = np.maximum(st.tendon_lengths - robot.rest0, robot.travel[0])
    slack = u > taut_at + 1e-9 * robot.rest0
    if not slack.any():
        return u, st, False
    u = np.where(slack, taut_at, u)
    return u, solver.solve(u), True


def _active_set_step(J: np.ndarray, e: np.ndarray, lam: float, u: np.ndarray, idle: np.ndarray,
                     travel: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """(step, free): a damped step on the tendons it may move; held are those at a travel limit that it
    pushes against, and idle ones it would pay out (a tendon cannot push)."""
    lo, hi = travel
    t = len(u)
    free = np.ones(t, bool)
    step = np.zeros(t)
    for _ in range(t + 1):
        step = np.zeros(t)
        step[free] = _damped(J[:, free], e, lam)
        held = (((u <= lo + 1e-12) & (step < 0)) | ((u >= hi - 1e-12) & (step > 0)) | (idle & (step > 0))) & free
        if not held.any():
            break
        free &= ~held
    return step, free


@dataclass
class _Trial:
    """What a backtracking search ends with: the accepted command and equilibrium (None: none improved)."""

    u: np.ndarray | None
    st: RobotState | None
    e: np.ndarray | None
    cost: float
    lam: float                     # the damping it ended with
    strained: bool                 # some trial exceeded the cable strain limit


def _backtrack(solver: RobotSolver, target: _Target, J: np.ndarray, e: np.ndarray, cost: float, u: np.ndarray,
               step: np.ndarray, free: np.ndarray, lam: float, tries: int = 12) -> _Trial:
    """Halve a step that breaks the strain limit; raise the damping (x4) of one that does not lower the cost."""
    robot = solver.robot
    strained = False
    for _ in range(tries):
        trial = np.clip(u + step, *robot.travel)
        st_try = solver.solve(trial)
        e_try = target.error(st_try)
        c_try = float(e_try @ e_try)
        if st_try.max_cable_strain > robot.strain_limit:
            strained = True
            step *= 0.5
            continue
        if c_try < cost:
            return _Trial(trial, st_try, e_try, c_try, lam, strained)
        lam *= 4.0
        step = np.zeros(len(u))
        step[free] = _damped(J[:, free], e, lam)
    return _Trial(None, None, None, cost, lam, strained)


def _reach(solver: RobotSolver, target: _Target, u: np.ndarray, *, max_iterations: int, damping: float,
           jacobian: str) -> tuple[np.ndarray, RobotState, int, str]:
    """Levenberg-Marquardt from command ``u`` toward the target: (command, state, iterations, limit).

    ``limit`` is '' or what stopped it short: 'travel', 'strain' or 'no progress'.
    """
    robot = solver.robot
    lo, hi = robot.travel
    st = solver.solve(u)
    e = target.error(st)
    cost = float(e @ e)
    lam = damping * max(robot.height, 1e-9)
    limit = ""
    it = 0
    while not target.done(st) and it < max_iterations:
        it += 1
        u, st, moved = _take_up_slack(solver, u, st)
        if moved:
            e = target.error(st)
            cost = float(e @ e)
        J = solver.jacobian(st, jacobian)[target.rows] * target.weights[:, None]
        step, free = _active_set_step(J, e, lam, u, _idle(st), robot.travel)
        if not np.any(step):
            limit = "travel"
            break
        found = _backtrack(solver, target, J, e, cost, u, step, free, lam)
        lam = found.lam
        if found.strained:
            limit = "strain"
        if found.u is None:
            st = solver.solve(u)                         # back to the best point
            limit = limit or "no progress"
            break
        u, st, e, cost = found.u, found.st, found.e, found.cost
        lam = max(lam / 3.0, 1e-9 * robot.height)
        limit = ""
        if np.any((u <= lo + 1e-12) | (u >= hi - 1e-12)) and not target.done(st):
            limit = "travel"
    return u, st, it, limit


# --------------------------------------------------------------------------------- 2. hold the state
def _hold_mean(solver: RobotSolver, u: np.ndarray, st: RobotState, mean_target: float, target: _Target,
               jacobian: str, iterations: int = 12) -> tuple[np.ndarray, RobotState, int]:
    """Move along the solutions of an orientation target to the state's mean command (see inverse)."""
    robot = solver.robot
    t = robot.tendon_count
    lo, hi = robot.travel
    it = 0
    for it in range(1, iterations + 1):
        em = mean_target - float(u.mean())
        if abs(em) <= MEAN_TOLERANCE:
            break
        idle = _idle(st)
        if idle.any() and em > 0:
            # paying out what carries nothing moves nothing: the mean is made up there
            paid = np.where(idle, np.minimum(u + em * t / idle.sum(), hi), u)
            st_paid = solver.solve(paid)
            if target.done(st_paid):
                u, st = paid, st_paid
            break
        J = solver.jacobian(st, jacobian)[3:5] * robot.height
        A = np.vstack([J, np.full((1, t), 1.0 / t)])
        rhs = np.concatenate([target.error(st), [em]])
        step = _damped(A, rhs, 1e-9)
        # a tendon cannot push: if the step would take a tension below zero, hold that tension at zero
        DT = solver.tension_jacobian(st)
        Tn = st.tendon_tensions + DT @ step
        k = int(np.argmin(Tn)) if np.any(Tn < 0) else -1
        if k >= 0:
            step = _damped(np.vstack([J, DT[k]]), np.concatenate([target.error(st), [-st.tendon_tensions[k]]]), 1e-9)
        accepted = False
        for _ in range(8):
            trial = np.clip(u + step, lo, hi)
            st_try = solver.solve(trial)
            closer = (st_try.tendon_tensions[k] < st.tendon_tensions[k] if k >= 0
                      else abs(mean_target - float(trial.mean())) < abs(em))
            if st_try.max_cable_strain <= robot.strain_limit and target.done(st_try) and closer:
                accepted = True
                break
            step = 0.5 * step
        if not accepted:
            st = solver.solve(u)
            break
        u, st = trial, st_try
    return u, st, it


# ----------------------------------------------------------------------------------------- 3. result
def _outcome(solver: RobotSolver, target: _Target, u: np.ndarray, st: RobotState, it: int, limit: str,
             max_iterations: int, solves: int) -> IKResult:
    """The result, with a message that says how it ended (and, if short of the target, which limit stopped it)."""
    robot = solver.robot
    perr, aerr = target.errors(st)
    reached = target.done(st)
    if reached:
        limit, message = "", f"reached in {it} iterations"
    else:
        why = {"travel": "a tendon is at its travel limit " + str(list(robot.travel)) + " m",
               "strain": f"the cable strain limit {robot.strain_limit:g} stops it",
               "no progress": "no step improves the error (outside the workspace)",
               "": f"not reached in {max_iterations} iterations"}[limit]
        errs = []
        if target.position is not None:
            errs.append(f"{perr * 1000:.3g} mm")
        if target.angles is not None:
            errs.append(f"{math.degrees(aerr):.3g} deg")
        message = f"unreachable: {why}; nearest pose {' / '.join(errs)} away"
    return IKResult(dL=u.copy(), state=st, reachable=reached, position_error=perr, angle_error=aerr,
                    iterations=it, solves=solves, limit=limit, message=message)


def inverse(solver: RobotSolver, *, position: Any = None, angles: Any = None, start: Any = None,
            position_tolerance: float = 1e-4, angle_tolerance: float = math.radians(0.1),
            max_iterations: int = 30, damping: float = 1e-3, jacobian: str = "analytic") -> IKResult:
    """Tendon commands dL whose relaxed pose reaches ``position`` (m, base frame) and/or ``angles``
    ((alpha, beta), rad), by damped least squares on the Jacobian with travel and strain limits.

    1. **Reach**: Levenberg-Marquardt steps on the pose error.  A tendon that carries nothing
       acts only when pulled: its slack is taken up first (the same equilibrium) so that its
       pull-side column is seen, and a step that would pay it out holds it instead.  Tendons at
       a travel limit that the step pushes further are held too (an active set); the cable
       strain limit is kept by backtracking.
    2. **Hold the state** (orientation targets only, which leave one tendon combination free):
       Newton steps on the square system [orientation, mean command] along the solutions, to the
       stiffness state's mean command.  When that would take a tendon's tension below zero (a
       tendon cannot push), the tendon's zero tension replaces the mean equation, and the mean is
       then made up by paying out that tendon, which then moves nothing.

    ``start`` is the command to start from (default: the stiffness state's neutral one).
    """
    robot = solver.robot
    target = _Target(position, angles, position_tolerance, angle_tolerance, robot.height)
    u = robot.neutral if start is None else np.clip(robot.command(start, "start"), *robot.travel)
    solves0 = solver.solves
    with single_threaded_blas():
        u, st, it, limit = _reach(solver, target, u, max_iterations=max_iterations, damping=damping,
                                  jacobian=jacobian)
        if target.position is None and target.done(st):
            u, st, extra = _hold_mean(solver, u, st, float(robot.neutral.mean()), target, jacobian)
            it += extra
    return _outcome(solver, target, u, st, it, limit, max_iterations, solver.solves - solves0)
