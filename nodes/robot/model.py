"""The tendon-driven tensegrity robot as a physical model: tendon lengths -> relaxed pose, and back.

Design
------
:class:`TendonRobot` is a plain value (it flows along wires): a form-found
:class:`~flowgraph_nodes.structure.model.Structure`, the goals that simulate it (its members
and supports, plus any loads), the tendon paths (anchor on the base plate,
through an eyelet on every plate, to the end plate), the tendons' EA, the
stiffness state (``pretension``) and the limits (tendon travel, cable strain).

Conventions (SI; angles in radians here, degrees at the nodes' ports):

* ``dL`` is always the change of each tendon's rest length from its length in
  the form-found structure (negative: shorter, pulled in by its winder).  At
  ``dL = 0`` the tendons are exactly taut with no force.  A stiffness state
  is a common shortening: its neutral command is ``dL = -pretension`` for
  every tendon.  This is what the winders must realise, so it is what
  ``actuator.winder`` takes.
* The **base frame** is fixed to the base plate: origin at its centroid, z its
  normal (toward the spine), x toward the anchor of tendon 0.  For the
  generator's spine that is the world frame.
* The **pose** is the end plate's: position its centroid (plus ``tool_offset``
  along its normal, for a sensor or tool), normal by Newell's method over the
  plate's nodes in ring order (no sign ambiguity, any n), frame (x toward the
  plate's first node).  Its tilt ``theta`` from the primary axis (base z) and
  direction ``phi`` give the **yaw and pitch** ``alpha = theta cos phi``,
  ``beta = theta sin phi``: the same convention as
  ``kinematics.constant_curvature`` (alpha tilts toward +x, i.e. toward
  tendon 0).
* **Strains** as in the paper, eps = dL / L against the form-found
  ("original") lengths, for cables (member length) and tendons (path length);
  the strain limit applies to the cables' elastic strain (L - L0) / L0.

:class:`RobotSolver` holds one warm-started static :class:`~flowgraph_nodes.solver.relax.Relaxation`
(Newton on the energy) and answers ``solve(dL)`` with a :class:`RobotState`.
Around an equilibrium it gives, without further solves:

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

:func:`inverse` is the simulated inverse kinematics.  It first reaches the target by
Levenberg-Marquardt steps on that Jacobian: the travel limits form an active set, a tendon that
carries nothing is one-sided (its slack is taken up first, it is never paid out to push), and the
cable strain limit is kept by backtracking.  An orientation target leaves one tendon combination
free; Newton steps along the solutions then bring the mean command to the stiffness state's, and
where that would need a tendon to push, that tendon's zero tension takes the mean's place and the
mean is made up by paying it out (it then carries nothing and moves nothing).  It reports the
residual error and whether the target was reached, and why not.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ..solver import Goal, Relaxation, RelaxResult, Tendon, flatten_goals
from ..structure.model import Structure

__all__ = ["TendonRobot", "RobotSolver", "RobotState", "Pose", "IKResult", "inverse", "solver_for", "default_tendon_paths",
           "newell_normal", "pose_angles"]


# ---------------------------------------------------------------------------------------- geometry
def newell_normal(points: np.ndarray) -> np.ndarray:
    """Unit normal of a polygon (k x 3, in order) by Newell's method: right-handed with the ring order."""
    p = np.asarray(points, float)
    q = np.concatenate([p[1:], p[:1]])
    d, s = p - q, p + q
    n = np.array([d[:, 1] @ s[:, 2], d[:, 2] @ s[:, 0], d[:, 0] @ s[:, 1]])
    norm = math.sqrt(float(n @ n))
    if norm == 0.0:
        raise ValueError("a plate's nodes are collinear: it has no normal")
    return n / norm


def pose_angles(normal: np.ndarray) -> tuple[float, float, float, float]:
    """(tilt theta, direction phi, yaw alpha, pitch beta) in radians of a unit axis in the base frame."""
    n = np.asarray(normal, float)
    theta = math.acos(max(-1.0, min(1.0, float(n[2]))))
    phi = math.atan2(float(n[1]), float(n[0])) if theta > 0.0 else 0.0
    return theta, phi, theta * math.cos(phi), theta * math.sin(phi)


def _ring_order(x: np.ndarray, idx: Sequence[int], axis: np.ndarray, centre: np.ndarray) -> list[int]:
    """Plate nodes sorted counter-clockwise about ``axis`` (so Newell's normal points along it)."""
    idx = list(idx)
    a = np.asarray(axis, float)
    ref = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - a * (ref @ a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    d = x[idx] - centre
    ang = np.arctan2(d @ e2, d @ e1)
    return [idx[i] for i in np.argsort(ang, kind="stable")]


def default_tendon_paths(structure: Structure, count: int = 3) -> list[list[int]]:
    """Tendon paths for a spine: ``count`` anchors on the base plate, 360/count degrees apart, each
    routed straight up through the node of every plate nearest to its anchor's angle (its eyelet).

    Uses the structure's plates in order (base, layers, top); node 0 of the base plate is tendon 0.
    """
    plates = [list(idx) for _, idx in structure.plates]
    if len(plates) < 2:
        raise ValueError("the structure has no plates to route tendons through (give the tendon paths)")
    x = np.asarray(structure.positions)
    base = plates[0]
    centre = x[base].mean(0)
    ang = lambda i: math.atan2(x[i, 1] - centre[1], x[i, 0] - centre[0])  # noqa: E731
    a0 = ang(base[0])
    paths = []
    for t in range(count):
        target = a0 + 2 * math.pi * t / count
        path = []
        for plate in plates:
            diff = [abs((ang(i) - target + math.pi) % (2 * math.pi) - math.pi) for i in plate]
            path.append(plate[int(np.argmin(diff))])
        paths.append(path)
    return paths


@dataclass(frozen=True)
class Pose:
    """The end effector's pose in the base frame (metres, radians)."""

    position: np.ndarray
    normal: np.ndarray
    frame: np.ndarray          # 3 x 3, columns: the plate's x, y, z axes
    tilt: float                # theta: angle of the normal from the primary axis
    direction: float           # phi: the direction it tilts toward, from +x
    alpha: float               # yaw = theta cos phi
    beta: float                # pitch = theta sin phi


# ------------------------------------------------------------------------------------------ robot
@dataclass(frozen=True, eq=False)
class TendonRobot:
    """A tendon-driven robot: structure + member goals + tendons + stiffness state + limits (a value)."""

    structure: Structure
    goals: tuple[Goal, ...]
    paths: tuple[np.ndarray, ...]
    rest0: np.ndarray                  # tendon path lengths in the form-found structure
    EA: np.ndarray
    pretension: float = 0.0
    travel: tuple[float, float] = (-0.05, 0.05)
    strain_limit: float = math.inf
    end_plate: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    base_plate: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    tool_offset: float = 0.0
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    axes: np.ndarray = field(default_factory=lambda: np.eye(3))   # rows: base x, y, z in world coordinates
    name: str = ""
    # the neutral equilibrium, once some solver has found it: every other solver starts there
    _neutral_points: list = field(default_factory=list, repr=False, compare=False)

    @classmethod
    def build(cls, structure: Structure, goals: Sequence[Goal] | None = None, *,
              paths: Sequence[Sequence[int | str]] | None = None, tendons: int = 3, EA: float | Sequence[float] = 500.0,
              pretension: float = 0.0, travel: Sequence[float] = (-0.05, 0.05), strain_limit: float = math.inf,
              end_plate: Sequence[int | str] | None = None, base_plate: Sequence[int | str] | None = None,
              tool_offset: float = 0.0, name: str = "") -> "TendonRobot":
        """Assemble a robot; ``goals`` default to the structure's members and supports."""
        if not isinstance(structure, Structure):
            raise ValueError(f"input 'structure': expected a Structure, got {type(structure).__name__}")
        x = np.asarray(structure.positions, float)
        if goals is None:
            from ..solver.goal_nodes import from_structure
            goals = from_structure(structure, {}, math.nan, math.inf)["goals"]
        goals = tuple(flatten_goals(list(goals)))
        if any(isinstance(g, Tendon) for g in goals):
            raise ValueError("input 'goals': the robot makes its own tendon goals; leave goals.tendon out")

        def lookup(values: Sequence[int | str], port: str) -> np.ndarray:
            out = []
            for v in values:
                if isinstance(v, str):
                    try:
                        out.append(structure.index(v))
                    except KeyError:
                        raise ValueError(f"input '{port}': no node named {v!r}") from None
                else:
                    if not 0 <= int(v) < len(x):
                        raise ValueError(f"input '{port}': node {v} does not exist (there are {len(x)})")
                    out.append(int(v))
            return np.asarray(out, np.int64)

        if paths is None or len(paths) == 0:
            plist = [np.asarray(p, np.int64) for p in default_tendon_paths(structure, tendons)]
        else:
            plist = [lookup(p if not isinstance(p, str) else [p], "paths") for p in paths]
        for t, p in enumerate(plist):
            if len(p) < 2:
                raise ValueError(f"input 'paths': tendon {t} needs at least 2 nodes, got {len(p)}")
        meta = structure.meta or {}
        plates = [list(idx) for _, idx in structure.plates]
        if end_plate is None or len(end_plate) == 0:
            end_plate = meta.get("end_plate") or (plates[-1] if plates else None)
        if base_plate is None or len(base_plate) == 0:
            base_plate = meta.get("base_plate") or (plates[0] if plates else None)
        if not end_plate or len(end_plate) < 3:
            raise ValueError("input 'end_plate': give at least 3 nodes of the end plate (the structure names none)")
        if not base_plate or len(base_plate) < 3:
            raise ValueError("input 'base_plate': give at least 3 nodes of the base plate (the structure names none)")
        ep, bp = lookup(end_plate, "end_plate"), lookup(base_plate, "base_plate")
        ea = np.broadcast_to(np.asarray(EA, float), (len(plist),)).copy()
        if np.any(~np.isfinite(ea)) or np.any(ea <= 0):
            raise ValueError(f"input 'EA': tendon axial stiffness must be > 0, got {ea.tolist()}")
        lo, hi = (float(v) for v in travel)
        if not lo < hi:
            raise ValueError(f"input 'travel': expected [min, max] with min < max, got {[lo, hi]}")
        if not lo <= -pretension <= hi:
            raise ValueError(f"input 'pretension': {pretension} m is outside the tendon travel {[lo, hi]}")
        if not strain_limit > 0:
            raise ValueError(f"input 'strain_limit': must be > 0, got {strain_limit}")
        # base frame: centroid of the base plate, z toward the end plate, x toward tendon 0's anchor
        origin = x[bp].mean(0)
        z = newell_normal(x[_ring_order(x, bp, x[ep].mean(0) - origin, origin)])
        if z @ (x[ep].mean(0) - origin) < 0:
            z = -z
        ax = x[plist[0][0]] - origin
        ax = ax - z * (ax @ z)
        if np.linalg.norm(ax) < 1e-12:
            ax = np.array([1.0, 0, 0]) - z * z[0]
        ax /= np.linalg.norm(ax)
        axes = np.array([ax, np.cross(z, ax), z])
        ep_sorted = np.asarray(_ring_order(x, ep, z, x[ep].mean(0)), np.int64)
        ptr = np.concatenate([[0], np.cumsum([len(p) for p in plist])]).astype(np.int64)
        rest0 = Tendon.path_lengths(x, ptr, np.concatenate(plist))
        for arr in (rest0, ea, ep_sorted, bp, origin, axes, *plist):
            arr.flags.writeable = False
        return cls(structure=structure, goals=goals, paths=tuple(plist), rest0=rest0, EA=ea,
                   pretension=float(pretension), travel=(lo, hi), strain_limit=float(strain_limit),
                   end_plate=ep_sorted, base_plate=bp, tool_offset=float(tool_offset), origin=origin, axes=axes,
                   name=name)

    # -- tendons ---------------------------------------------------------------------------
    @property
    def tendon_count(self) -> int:
        return len(self.paths)

    @property
    def neutral(self) -> np.ndarray:
        """The stiffness state's command: every tendon shortened by the pretension."""
        return np.full(self.tendon_count, -self.pretension)

    def command(self, dL: Any, port: str = "dL") -> np.ndarray:
        """dL as a (t,) float array (one value: the same for every tendon); the message names the port."""
        d = np.asarray(dL, float).reshape(-1)
        if d.size == 1:
            d = np.full(self.tendon_count, float(d[0]))
        if d.shape != (self.tendon_count,):
            raise ValueError(f"input '{port}': expected {self.tendon_count} tendon length changes, got {d.size}")
        if not np.all(np.isfinite(d)):
            raise ValueError(f"input '{port}': tendon length changes must be finite, got {d.tolist()}")
        return d

    def command_or_neutral(self, dL: Any, port: str = "dL") -> np.ndarray:
        """``command(dL)``, or the stiffness state's neutral command when dL is not given (None or [])."""
        if dL is None or (isinstance(dL, (list, tuple)) and not len(dL)):
            return self.neutral
        return self.command(dL, port)

    def travel_violation(self, dL: np.ndarray) -> str:
        lo, hi = self.travel
        bad = np.flatnonzero((dL < lo - 1e-12) | (dL > hi + 1e-12))
        if not len(bad):
            return ""
        t = int(bad[0])
        return f"tendon {t}: dL {dL[t]:.4g} m is outside its travel [{lo:.4g}, {hi:.4g}] m"

    def tendon_goal(self, dL: np.ndarray) -> Tendon:
        rest = self.rest0 + dL
        if np.any(rest <= 0):
            t = int(np.flatnonzero(rest <= 0)[0])
            raise ValueError(f"input 'dL': tendon {t} would get a rest length of {rest[t]:.4g} m (must stay > 0)")
        return Tendon(list(self.paths), rest, self.EA, labels=self._tendon_labels)

    @functools.cached_property
    def _tendon_labels(self) -> list[str]:
        names = self.structure.names
        return [f"tendon {t} {names[int(p[0])]}-{names[int(p[-1])]}" for t, p in enumerate(self.paths)]

    @functools.cached_property
    def anchors(self) -> tuple[np.ndarray, float]:
        """The tendon anchors' angles about the primary axis (rad, from base x) and their mean distance from it (m)."""
        a = self.to_base(np.asarray(self.structure.positions)[[int(p[0]) for p in self.paths]])
        return np.arctan2(a[:, 1], a[:, 0]), float(np.mean(np.hypot(a[:, 0], a[:, 1])))

    # -- pose --------------------------------------------------------------------------------
    def to_base(self, points: np.ndarray) -> np.ndarray:
        return (np.asarray(points) - self.origin) @ self.axes.T

    def pose(self, x: np.ndarray) -> Pose:
        p = self.to_base(np.asarray(x)[self.end_plate])
        c = p.mean(0)
        nrm = newell_normal(p)
        ex = p[0] - c
        ex = ex - nrm * (ex @ nrm)
        ex /= math.sqrt(float(ex @ ex))
        ey = np.array([nrm[1] * ex[2] - nrm[2] * ex[1], nrm[2] * ex[0] - nrm[0] * ex[2], nrm[0] * ex[1] - nrm[1] * ex[0]])
        frame = np.column_stack([ex, ey, nrm])
        theta, phi, a, b = pose_angles(nrm)
        return Pose(position=c + self.tool_offset * nrm, normal=nrm, frame=frame, tilt=theta, direction=phi,
                    alpha=a, beta=b)

    def pose_vector(self, x: np.ndarray) -> np.ndarray:
        """[x, y, z, alpha, beta]: what the IK matches (smooth through the axis, unlike tilt/direction)."""
        q = self.pose(x)
        return np.concatenate([q.position, [q.alpha, q.beta]])

    @property
    def height(self) -> float:
        """Distance from the base to the end plate in the form-found structure (scales angle errors)."""
        return float(np.linalg.norm(self.pose(self.structure.positions).position))

    def cable_mask(self) -> np.ndarray:
        return np.array([k == "cable" for k in self.structure.kinds])


def _path_gradient(x: np.ndarray, path: np.ndarray) -> np.ndarray:
    """d(polyline length)/d(positions of its points): (len(path), 3), the unit pulls at each point."""
    d = x[path[1:]] - x[path[:-1]]
    u = d / np.linalg.norm(d, axis=1)[:, None]
    g = np.zeros((len(path), 3))
    g[:-1] -= u
    g[1:] += u
    return g


# ------------------------------------------------------------------------------------------ state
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


class RobotSolver:
    """Warm-started equilibria of one robot: solve(dL), sensitivities, Jacobian, stiffness, compliance."""

    def __init__(self, robot: TendonRobot, *, rtol: float = 1e-9, xtol: float = 1e-10, max_iterations: int = 2000,
                 predict: bool = True):
        self.robot = robot
        self.predict = predict
        self._sens: np.ndarray | None = None
        self.max_iterations = int(max_iterations)
        start = robot._neutral_points[0] if robot._neutral_points else robot.structure.positions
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
        if res.converged and not robot._neutral_points and np.array_equal(d, robot.neutral):
            robot._neutral_points.append(res.points.copy())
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


def solver_for(holder: Any, robot: Any) -> RobotSolver:
    """``holder``'s warm-started solver for ``robot`` (kept as ``holder._solver``; a new robot gets a new one)."""
    if not isinstance(robot, TendonRobot):
        raise ValueError(f"input 'robot': expected a robot from kinematics.robot, got {type(robot).__name__}")
    s = getattr(holder, "_solver", None)
    if s is None or s.robot is not robot:
        s = holder._solver = RobotSolver(robot)
    return s


# --------------------------------------------------------------------------------- inverse kinematics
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


def _hold_mean(solver: RobotSolver, u: np.ndarray, st: RobotState, mean_target: float, error: Any, done: Any,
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
            if done(st_paid):
                u, st = paid, st_paid
            break
        J = solver.jacobian(st, jacobian)[3:5] * robot.height
        A = np.vstack([J, np.full((1, t), 1.0 / t)])
        rhs = np.concatenate([error(st), [em]])
        step = _damped(A, rhs, 1e-9)
        # a tendon cannot push: if the step would take a tension below zero, hold that tension at zero
        DT = solver.tension_jacobian(st)
        Tn = st.tendon_tensions + DT @ step
        k = int(np.argmin(Tn)) if np.any(Tn < 0) else -1
        if k >= 0:
            step = _damped(np.vstack([J, DT[k]]), np.concatenate([error(st), [-st.tendon_tensions[k]]]), 1e-9)
        accepted = False
        for _ in range(8):
            trial = np.clip(u + step, lo, hi)
            st_try = solver.solve(trial)
            closer = (st_try.tendon_tensions[k] < st.tendon_tensions[k] if k >= 0
                      else abs(mean_target - float(trial.mean())) < abs(em))
            if st_try.max_cable_strain <= robot.strain_limit and done(st_try) and closer:
                accepted = True
                break
            step = 0.5 * step
        if not accepted:
            st = solver.solve(u)
            break
        u, st = trial, st_try
    return u, st, it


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
    """
    robot = solver.robot
    t = robot.tendon_count
    if position is None and angles is None:
        raise ValueError("input 'target': give a target position, or target angles (alpha, beta)")
    tp = None if position is None else np.asarray(position, float).reshape(-1)
    ta = None if angles is None else np.asarray(angles, float).reshape(-1)
    if tp is not None and (tp.shape != (3,) or not np.all(np.isfinite(tp))):
        raise ValueError(f"input 'target': expected a finite 3-vector (m), got {np.asarray(position).tolist()}")
    if ta is not None and (ta.shape != (2,) or not np.all(np.isfinite(ta))):
        raise ValueError(f"input 'angles': expected finite (alpha, beta), got {np.asarray(angles).tolist()}")
    H = robot.height
    lo, hi = robot.travel
    rows = ([0, 1, 2] if tp is not None else []) + ([3, 4] if ta is not None else [])
    goal = np.zeros(5)
    if tp is not None:
        goal[:3] = tp
    if ta is not None:
        goal[3:] = ta
    w = np.array([1.0, 1.0, 1.0, H, H])[rows]            # angle errors weighted as arc lengths at the tip
    mean_target = float(robot.neutral.mean())

    def error(st: RobotState) -> np.ndarray:
        return (goal - st.pose_vector)[rows] * w

    def done(st: RobotState) -> bool:
        q = st.pose_vector
        ok = True
        if tp is not None:
            ok &= float(np.linalg.norm(q[:3] - tp)) <= position_tolerance
        if ta is not None:
            ok &= float(np.linalg.norm(q[3:] - ta)) <= angle_tolerance
        return bool(ok) and st.converged

    def limited(step: np.ndarray, u: np.ndarray, hold: np.ndarray) -> np.ndarray:
        """Tendons a step may not move: at a travel limit it pushes against, or idle and paid out."""
        return (((u <= lo + 1e-12) & (step < 0)) | ((u >= hi - 1e-12) & (step > 0)) | (hold & (step > 0)))

    u = robot.neutral if start is None else np.clip(robot.command(start, "start"), lo, hi)
    solves0 = solver.solves
    st = solver.solve(u)
    e = error(st)
    cost = float(e @ e)
    lam = damping * max(H, 1e-9)
    limit = ""
    it = 0
    # -- 1. reach ------------------------------------------------------------------------------
    while not done(st) and it < max_iterations:
        it += 1
        taut_at = np.maximum(st.tendon_lengths - robot.rest0, lo)
        slack = u > taut_at + 1e-9 * robot.rest0
        if slack.any():
            u = np.where(slack, taut_at, u)
            st = solver.solve(u)
            e = error(st)
            cost = float(e @ e)
        J = solver.jacobian(st, jacobian)[rows] * w[:, None]
        idle = _idle(st)
        free = np.ones(t, bool)
        for _ in range(t + 1):                           # the active set
            step = np.zeros(t)
            step[free] = _damped(J[:, free], e, lam)
            held = limited(step, u, idle) & free
            if not held.any():
                break
            free &= ~held
        if not np.any(step):
            limit = "travel"
            break
        accepted = False
        for _ in range(12):                              # backtrack, within the strain limit
            trial = np.clip(u + step, lo, hi)
            st_try = solver.solve(trial)
            e_try = error(st_try)
            c_try = float(e_try @ e_try)
            if st_try.max_cable_strain > robot.strain_limit:
                limit = "strain"
                step *= 0.5
                continue
            if c_try < cost:
                accepted = True
                break
            lam *= 4.0
            step = np.zeros(t)
            step[free] = _damped(J[:, free], e, lam)
        if not accepted:
            st = solver.solve(u)                         # back to the best point
            limit = limit or "no progress"
            break
        u, st, e, cost = trial, st_try, e_try, c_try
        lam = max(lam / 3.0, 1e-9 * H)
        limit = ""
        if np.any((u <= lo + 1e-12) | (u >= hi - 1e-12)) and not done(st):
            limit = "travel"
    # -- 2. hold the stiffness state ---------------------------------------------------------
    if tp is None and done(st):
        u, st, extra = _hold_mean(solver, u, st, mean_target, error, done, jacobian)
        it += extra
    q = st.pose_vector
    perr = float(np.linalg.norm(q[:3] - tp)) if tp is not None else math.nan
    aerr = float(np.linalg.norm(q[3:] - ta)) if ta is not None else math.nan
    reached = done(st)
    if reached:
        limit, message = "", f"reached in {it} iterations"
    else:
        why = {"travel": "a tendon is at its travel limit " + str([lo, hi]) + " m",
               "strain": f"the cable strain limit {robot.strain_limit:g} stops it",
               "no progress": "no step improves the error (outside the workspace)",
               "": f"not reached in {max_iterations} iterations"}[limit]
        errs = []
        if tp is not None:
            errs.append(f"{perr * 1000:.3g} mm")
        if ta is not None:
            errs.append(f"{math.degrees(aerr):.3g} deg")
        message = f"unreachable: {why}; nearest pose {' / '.join(errs)} away"
    return IKResult(dL=u.copy(), state=st, reachable=reached, position_error=perr, angle_error=aerr,
                    iterations=it, solves=solver.solves - solves0, limit=limit, message=message)
