"""The robot's static equilibria, warm-started, and their linearisation.

Design
------
:class:`RobotSolver` holds one warm-started static :class:`~flowgraph_nodes.solver.Relaxation`
(Newton on the energy) for one :class:`~flowgraph_nodes.robot.model.TendonRobot` and answers
``solve(dL)`` with a :class:`RobotState`.  Its first solve starts from the robot's neutral
equilibrium when the robot carries one (:func:`equilibrate`), else from the form-found
positions; every later one from the linear response of the last (below).  Around an
equilibrium it gives, without further solves:

* the **sensitivity** dx/d(dL) by the implicit function theorem: at
  equilibrium f(x, L0) = 0, so K dx = (df/dL0) dL0 with K the tangent
  stiffness (the energy's Hessian) and, for a taut tendon of tension
  T = EA (L / L0 - 1), df/dL0 = (EA L / L0^2) g with g = dL/dx;
* the pose **Jacobian** (3 x t position, 2 x t yaw/pitch) from it, the pose's
  own derivative taken by differencing the cheap pose function along those t
  directions; or, as a check, by finite differences of full solves;
* the **tangent stiffness** (material plus geometric) over free coordinates,
  and the end plate's **compliance**: a force F shared equally by the plate's
  nodes moves its centroid by C F, C = G^T K^-1 G.

A solver is state: it belongs to one node, which keeps it in a :class:`SolverCache` made in its
``setup()`` (a new robot value on the input gets a new solver).  Nothing is kept on the robot,
so two nodes given the same robot never share a solver.  Solves run with one BLAS thread
(:func:`~flowgraph_nodes.solver.single_threaded_blas`): the matrices are a few hundred rows.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..solver import Relaxation, RelaxResult, single_threaded_blas
from .model import Pose, TendonRobot

__all__ = ["RobotSolver", "RobotState", "SolverCache", "equilibrate"]


@dataclass
class RobotState:
    """An equilibrium of the robot for one tendon command."""

    dL: np.ndarray
    points: np.ndarray
    pose: Pose
    result: RelaxResult
    converged: bool
    member_strains: np.ndarray      # dL / L of each structure member vs the form-found length
    elastic_strains: np.ndarray     # (L - L0) / L0 of each structure member
    tendon_lengths: np.ndarray
    tendon_strains: np.ndarray      # dL / L of each tendon path vs its form-found length
    tendon_tensions: np.ndarray
    max_cable_strain: float         # the largest elastic strain of a cable (what the strain limit bounds)

    @property
    def pose_vector(self) -> np.ndarray:
        """[x, y, z, alpha, beta] of this state (see TendonRobot.pose_vector)."""
        q = self.pose
        return np.array([q.position[0], q.position[1], q.position[2], q.alpha, q.beta])


def _path_gradient(x: np.ndarray, path: np.ndarray) -> np.ndarray:
    """d(polyline length)/d(positions of its points): (len(path), 3), the unit pulls at each point."""
    d = x[path[1:]] - x[path[:-1]]
    u = d / np.linalg.norm(d, axis=1)[:, None]
    g = np.zeros((len(path), 3))
    g[:-1] -= u
    g[1:] += u
    return g


class RobotSolver:
    """Warm-started equilibria of one robot: solve(dL), sensitivities, Jacobian, stiffness, compliance."""

    def __init__(self, robot: TendonRobot, *, rtol: float = 1e-9, xtol: float = 1e-10, max_iterations: int = 2000,
                 predict: bool = True):
        self.robot = robot
        self.predict = predict
        self._sens: np.ndarray | None = None
        self.max_iterations = int(max_iterations)
        start = robot.neutral_points if robot.neutral_points is not None else robot.structure.positions
        self.relaxation = Relaxation(start, list(robot.goals) + [robot.tendon_goal(robot.neutral)],
                                     mode="static", rtol=rtol, xtol=xtol)
        self._dL: np.ndarray | None = None
        self._state: RobotState | None = None
        self._members = len(robot.structure.members)
        self._L_form = robot.structure.lengths()
        self._cables = robot.cable_mask()
        self.solves = 0
        self.iterations = 0

    def solve(self, dL: Any) -> RobotState:
        """The equilibrium for tendon command dL (warm-started from the last one)."""
        robot = self.robot
        d = robot.command(dL)
        if self._state is not None and np.array_equal(d, self._dL):
            return self._state
        r = self.relaxation
        with single_threaded_blas():
            if self.predict and self._state is not None:
                # predictor-corrector: start Newton from the linear response of the last equilibrium
                # (dx = X d(dL), X by the implicit function theorem), a few iterations instead of dozens
                step = d - self._dL
                limit = 0.25 * robot.height
                dx = self.sensitivity(self._state) @ step
                big = float(np.abs(dx).max()) if dx.size else 0.0
                if np.isfinite(big) and big > 0:
                    r.warm_start(self._state.points + dx * min(1.0, limit / big))
            r.set_goals(list(robot.goals) + [robot.tendon_goal(d)])
            before = r.iterations
            res = r.run(self.max_iterations)
        self.solves += 1
        self.iterations += r.iterations - before
        self._dL = d.copy()
        self._state = self._make_state(d, res)
        self._sens = None
        return self._state

    def _make_state(self, d: np.ndarray, res: RelaxResult) -> RobotState:
        m = self._members
        L = res.lengths[:m]
        elastic = res.strains[:m]
        tL = res.lengths[m:]
        cable_max = float(np.max(elastic[self._cables])) if self._cables.any() else 0.0
        st = RobotState(dL=d.copy(), points=res.points, pose=self.robot.pose(res.points), result=res,
                        converged=res.converged, member_strains=(L - self._L_form) / self._L_form,
                        elastic_strains=elastic, tendon_lengths=tL, tendon_strains=(tL - self.robot.rest0) / self.robot.rest0,
                        tendon_tensions=res.forces[m:], max_cable_strain=cable_max)
        return st

    # -- linearisation -------------------------------------------------------------------------
    def stiffness(self, state: RobotState) -> tuple[Any, np.ndarray]:
        """Tangent stiffness (CSR, free coordinates) at the state, and the free coordinates' flat indices."""
        return self.relaxation.stiffness(state.points)

    def _tendon_load(self, state: RobotState) -> np.ndarray:
        """df/d(dL): 3N x t, the force change per unit rest-length change of each taut tendon."""
        robot = self.robot
        x = state.points
        B = np.zeros((x.size, robot.tendon_count))
        L0 = robot.rest0 + state.dL
        for t, p in enumerate(robot.paths):              # t is 3: not a hot loop
            L = state.tendon_lengths[t]
            if L < L0[t] * (1.0 - 1e-9):
                continue                                 # slack: no effect (just taut counts: the pull side)
            col = np.zeros_like(x)
            np.add.at(col, p, _path_gradient(x, p) * (robot.EA[t] * L / L0[t] ** 2))
            B[:, t] = col.reshape(-1)
        return B

    def sensitivity(self, state: RobotState) -> np.ndarray:
        """dx/d(dL): (N, 3, t) position change per metre of tendon command, by the implicit function theorem."""
        if state is self._state and self._sens is not None:
            return self._sens
        X = self._sensitivity(state)
        if state is self._state:
            self._sens = X
        return X

    def _sensitivity(self, state: RobotState) -> np.ndarray:
        from scipy.sparse.linalg import splu

        K, free = self.stiffness(state)
        B = self._tendon_load(state)[free]
        X = np.zeros((state.points.size, self.robot.tendon_count))
        if B.any():
            try:
                X[free] = splu(K.tocsc()).solve(B)
            except RuntimeError:                          # singular: a mechanism at this state
                X[free] = np.linalg.lstsq(K.toarray(), B, rcond=None)[0]
        return X.reshape(state.points.shape + (self.robot.tendon_count,))

    def tension_jacobian(self, state: RobotState) -> np.ndarray:
        """dT/d(dL): t x t, each taut tendon's tension change per metre of command (slack: zero)."""
        robot = self.robot
        X = self.sensitivity(state)
        x = state.points
        L0 = robot.rest0 + state.dL
        D = np.zeros((robot.tendon_count, robot.tendon_count))
        for j, p in enumerate(robot.paths):
            L = state.tendon_lengths[j]
            if L < L0[j] * (1.0 - 1e-9):
                continue
            dL_du = np.einsum("pk,pki->i", _path_gradient(x, p), X[p])   # path length change per command
            k = robot.EA[j] / L0[j]
            D[j] = k * dL_du
            D[j, j] -= robot.EA[j] * L / L0[j] ** 2            # its own rest length: T = EA (L / L0 - 1)
        return D

    def jacobian(self, state: RobotState, method: str = "analytic", step: float = 1e-6) -> np.ndarray:
        """d[x, y, z, alpha, beta] / d(dL): 5 x t (metres and radians per metre)."""
        robot = self.robot
        p0 = state.pose_vector
        J = np.zeros((5, robot.tendon_count))
        if method == "analytic":
            X = self.sensitivity(state)
            scale = max(float(np.abs(X).max()), 1e-12)
            h = step * robot.height / scale              # a small, well-scaled displacement along each column
            for t in range(robot.tendon_count):
                J[:, t] = (robot.pose_vector(state.points + h * X[..., t]) - p0) / h
            return J
        if method != "finite_difference":
            raise ValueError(f"jacobian must be 'analytic' or 'finite_difference', got {method!r}")
        base = state.dL.copy()
        for t in range(robot.tendon_count):
            d = base.copy()
            d[t] -= step                                 # pulling: the side on which a just-taut tendon acts
            J[:, t] = (p0 - self.solve(d).pose_vector) / step
        self.solve(base)                                  # leave the solver at the state
        return J

    def compliance(self, state: RobotState) -> np.ndarray:
        """3 x 3 end-plate compliance (m/N, base frame): centroid displacement per newton shared by its nodes."""
        from scipy.sparse.linalg import splu

        robot = self.robot
        K, free = self.stiffness(state)
        n = state.points.shape[0]
        G = np.zeros((3 * n, 3))
        k = len(robot.end_plate)
        for j in range(3):
            world = robot.axes[j]                        # a unit force along base axis j, in world coordinates
            for i in robot.end_plate:
                G[3 * i:3 * i + 3, j] = world / k
        Gf = G[free]
        try:
            U = splu(K.tocsc()).solve(Gf)
        except RuntimeError:
            return np.full((3, 3), math.inf)
        disp = np.zeros((3 * n, 3))
        disp[free] = U
        # centroid displacement (world) -> base frame
        c = np.stack([disp[:, j].reshape(n, 3)[robot.end_plate].mean(0) for j in range(3)], axis=1)
        return robot.axes @ c


def equilibrate(robot: TendonRobot, **options: Any) -> TendonRobot:
    """The robot with its neutral equilibrium (``neutral_points``), where every solver of it will start.

    One solve of the stiffness state's command from the form-found positions (``options`` go to
    :class:`RobotSolver`).  A robot whose neutral solve does not converge is returned as it is.
    """
    state = RobotSolver(robot, **options).solve(robot.neutral)
    if not state.converged:
        return robot
    return replace(robot, neutral_points=state.points)


class SolverCache:
    """A node's own warm-started solver: kept while the same robot value arrives, replaced for a new one.

    A node makes one in ``setup()`` and asks it for the solver in ``compute()``; ``options`` go to
    :class:`RobotSolver`.  Nothing is stored on the robot or on the node from outside.
    """

    def __init__(self, **options: Any):
        self.options = options
        self.solver: RobotSolver | None = None

    def get(self, robot: Any, port: str = "robot") -> RobotSolver:
        """The solver for ``robot``: the last one if it is the same value, else a new one."""
        if not isinstance(robot, TendonRobot):
            raise ValueError(f"input '{port}': expected a robot from kinematics.robot, got {type(robot).__name__}")
        if self.solver is None or self.solver.robot is not robot:
            self.solver = RobotSolver(robot, **self.options)
        return self.solver
