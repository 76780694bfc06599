"""The parametrised forward model a calibration fits: motor steps -> tendon length changes -> relaxed pose.

Design
------
A recorded run gives, per row, each tendon's motor position (whole steps, or a tendon length change
in metres) and the pose the robot was measured in.  :class:`ForwardModel` predicts that pose from
the unknown parameters (:data:`PARAMETERS`), through the physics of
:mod:`flowgraph_nodes.robot.equilibrium`:

1. **steps -> dL** (the winder, :mod:`flowgraph_nodes.robot.actuator`, plus what the routing adds)::

       dL_i = steps_i * 2 pi r_w / (steps_per_rev * microsteps) - p + o_i,    o_0 = -(o_1 + ... + o_{t-1})

   ``r_w`` the winder radius, ``p`` the common shortening of the tendons at zero steps (the stiffness
   state's **pretension** when the motors were zeroed at it, after the tendons were tensioned; see
   ``zero`` in :meth:`ForwardModel.calibrated_robot`), ``o_i`` the **routing offsets**: each tendon's
   own length error at zero (a knot, an eyelet, a drum wrap).  The offsets' mean and ``p`` enter
   ``dL`` identically: no data can tell them apart (the least squares problem would be exactly
   singular along that direction).  So the offsets are fitted with zero mean: ``offset1 .. offset{t-1}``
   are free and tendon 0's is minus their sum (its value and standard error are derived), while the
   common part is the pretension.  (Fixing one offset at zero instead would only move the common
   part into ``p`` and the others; zero mean keeps the tendons symmetric.)  A log of lengths
   (``dL0..``) skips the winder: ``dL_i = dL_log_i - p + o_i``.
2. **dL -> pose**: the equilibrium of the robot rebuilt for the trial **cable EA** (the rubber
   cables' axial stiffness: each cable member's goal stiffness EA / L0 scales with it; struts and
   supports keep theirs) and **tendon EA** (:attr:`TendonRobot.EA`, scaled alike), solved by
   :class:`~flowgraph_nodes.robot.equilibrium.RobotSolver`.  The pose is the end plate's
   ``[x, y, z, alpha, beta]`` in the base frame (m, rad; see :mod:`flowgraph_nodes.robot.model`).

Without external loads only the *ratio* of the cable to the tendon EA shapes an equilibrium
reached by imposed tendon lengths: scaling every stiffness together scales every force and moves
nothing (the struts, 5 orders stiffer, hardly count).  So the two EAs are an unidentifiable pair
from poses alone, and with 500 N tendons that barely stretch even the ratio is hardly seen.  A load
breaks the tie: the sensor's weight on the end plate sags the spine by an amount the cables' EA
sets, which is how a log determines it (:mod:`flowgraph_nodes.calibrate.synthetic`).  Fit the
cables' EA (the rubber is the uncertain one) and keep the tendons'.

**The analytic Jacobian** (:meth:`ForwardModel.jacobian`), row by row from the implicit function
theorem at each equilibrium, with one factorisation of the tangent stiffness K per row
(:func:`_row_jacobian`): ``K dx = b`` for each tendon's rest length (b its force change per metre,
the formula of :meth:`RobotSolver.sensitivity`) and for the cable EA (b the cables' own forces over
EA_c: they are linear in it), the pose's derivative by central differences of the cheap pose
function along each ``dx``.  The dL-type parameters (``r_w``, ``p``, the offsets) then follow by the
chain rule through d(dL)/d(parameter); the tendon EA too, exactly: a stiffer tendon pulls like a
shorter one (``T = EA (L / L0 - 1)``, so ``dEA`` acts as ``dL0 = -(L - L0) L0 / (EA L) dEA`` along
the same force direction).  The tests check it against finite differences of full solves.

**Caches** (the model is state: it belongs to one node or one fit): a warm-started solver per trial
(cable EA, tendon EA) pair, the last few kept; and each log row's last equilibrium, where that row's
next solve starts, so an evaluation at nearby parameters (a fit's next step) takes a few Newton
iterations per row (2 to 5; about 5 ms a row for the paper's spine).  The first evaluation solves
the rows in log order, each from the one before.  A warm start far from the answer could in
principle land on another equilibrium branch (the fit keeps its trial steps small for that reason:
:mod:`flowgraph_nodes.calibrate.fit`).
"""
from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, replace
from typing import Any, Mapping, Sequence

import numpy as np

from ..solver import Members
from ..robot.equilibrium import RobotSolver, RobotState
from ..robot.model import TendonRobot

__all__ = ["Parameter", "PARAMETERS", "ForwardModel", "parameter_names", "cable_EA", "with_stiffness",
           "POSE_CHANNELS"]

#: the pose vector's channels as a log records them: position (m) and yaw / pitch (rad here, deg in a log)
POSE_CHANNELS = ("x", "y", "z", "yaw", "pitch")


@dataclass(frozen=True)
class Parameter:
    """One model parameter: its name, the unit it is shown in (``factor`` of those per SI unit), its
    internal scale for the optimiser (SI units per scaled unit, so that a unit step moves the poses
    about equally for every parameter) and a description."""

    name: str
    unit: str
    factor: float
    scale: float
    doc: str


_LENGTH = dict(unit="mm", factor=1e3)
#: The parameters by kind; the offsets are one per tendon beyond the first (:func:`parameter_names`).
PARAMETERS: dict[str, Parameter] = {
    "winder_radius": Parameter("winder_radius", **_LENGTH, scale=1e-4,
                               doc="drum radius r_w of every winder (steps -> dL); steps logs only"),
    "pretension": Parameter("pretension", **_LENGTH, scale=1e-3,
                            doc="common shortening p of the tendons at zero steps"),
    "offset": Parameter("offset", **_LENGTH, scale=1e-3,
                        doc="tendon i's routing offset o_i (length error at zero); zero mean"),
    "cable_EA": Parameter("cable_EA", unit="N", factor=1.0, scale=0.0,      # scale: 10 % of the initial value
                          doc="axial stiffness of the structure's cables (rubber)"),
    "tendon_EA": Parameter("tendon_EA", unit="N", factor=1.0, scale=0.0,
                           doc="axial stiffness of the tendons"),
}


def parameter_names(tendons: int = 3) -> list[str]:
    """Every free-able parameter of a robot with ``tendons`` tendons, in the model's order.

    >>> parameter_names(3)
    ['winder_radius', 'pretension', 'offset1', 'offset2', 'cable_EA', 'tendon_EA']
    """
    return (["winder_radius", "pretension"] + [f"offset{i}" for i in range(1, tendons)]
            + ["cable_EA", "tendon_EA"])


def parameter(name: str) -> Parameter:
    """The :class:`Parameter` of a name (``offset2`` is an ``offset``); KeyError for an unknown one."""
    if name.startswith("offset") and name[6:].isdigit():
        return replace(PARAMETERS["offset"], name=name)
    return PARAMETERS[name]


# ------------------------------------------------------------------------------------ stiffness
def _cable_rows(goal: Members) -> np.ndarray:
    return np.array([k == "cable" for k in goal.kinds], bool) if goal.kinds is not None else np.zeros(len(goal), bool)


def cable_EA(robot: TendonRobot) -> float:
    """The robot's cable EA (N): the median over its cable members' goals of stiffness x rest length.

    Raises ValueError when its goals have no member labelled a cable (goals.from_structure labels them).
    """
    values = []
    for g in robot.goals:
        if isinstance(g, Members):
            rows = _cable_rows(g)
            values.append(np.asarray(g.stiffness)[rows] * np.asarray(g.rest)[rows])
    ea = np.concatenate(values) if values else np.zeros(0)
    if not ea.size:
        raise ValueError("the robot's goals have no member labelled a cable (kinds): its cable EA cannot be set")
    return float(np.median(ea))


def with_stiffness(robot: TendonRobot, cable_scale: float = 1.0, tendon_scale: float = 1.0) -> TendonRobot:
    """The robot with every cable member's stiffness times ``cable_scale`` and its tendons' EA times
    ``tendon_scale`` (struts, supports and loads as they are; rest lengths unchanged)."""
    if cable_scale == 1.0 and tendon_scale == 1.0:
        return robot
    goals = []
    for g in robot.goals:
        if cable_scale != 1.0 and isinstance(g, Members) and _cable_rows(g).any():
            k = np.where(_cable_rows(g), np.asarray(g.stiffness) * cable_scale, g.stiffness)
            g = Members(g.pairs, g.lower, g.upper, k, rest=g.rest, area=g.area, kind=g.kind, labels=g.labels,
                        kinds=g.kinds)
        goals.append(g)
    ea = np.array(robot.EA) * tendon_scale
    ea.flags.writeable = False
    return replace(robot, goals=tuple(goals), EA=ea)


def _cable_force_per_EA(robot: TendonRobot, x: np.ndarray, cable_ea: float) -> np.ndarray:
    """d(force)/d(cable EA) at positions x: the cables' own forces over the cable EA (they are linear in it)."""
    f = np.zeros_like(x)
    for g in robot.goals:
        if not isinstance(g, Members):
            continue
        rows = np.flatnonzero(_cable_rows(g))
        if not rows.size:
            continue
        i, j = g.pairs[rows, 0], g.pairs[rows, 1]
        d = x[j] - x[i]
        L = np.linalg.norm(d, axis=1)
        lo, hi, k = g.lower[rows], g.upper[rows], g.stiffness[rows]
        e = np.where(L > hi, L - hi, np.where(L < lo, L - lo, 0.0))
        s = np.where(L > 0, k * e / np.where(L > 0, L, 1.0), 0.0)[:, None] * d     # tension along i -> j
        np.add.at(f, i, s)
        np.add.at(f, j, -s)
    return f / cable_ea


def _row_jacobian(solver: RobotSolver, st: RobotState, cable_ea: float | None) -> np.ndarray:
    """5 x (t [+ 1]): d(pose)/d(dL_i) of each tendon [and d(pose)/d(cable EA)] at an equilibrium whose goals
    are the solver's current ones.

    One factorisation of the tangent stiffness K for every column: ``K dx = b``, with ``b`` a taut
    tendon's force change per metre of rest length, ``(EA L / L0^2) dL/dx`` (the formula of
    :meth:`RobotSolver.sensitivity`), or the cables' forces per newton of their EA; the pose's own
    derivative by central differences of the pose function along each ``dx``.
    """
    from scipy.sparse.linalg import splu

    robot = solver.robot
    x = st.points
    K, free = solver.stiffness(st)
    t = robot.tendon_count
    cols = t + (cable_ea is not None)
    b = np.zeros((x.size, cols))
    L0 = robot.rest0 + st.dL
    for i, p in enumerate(robot.paths):
        L = st.tendon_lengths[i]
        if L < L0[i] * (1.0 - 1e-9):
            continue                                   # slack: its rest length does nothing
        d = x[p[1:]] - x[p[:-1]]
        u = d / np.linalg.norm(d, axis=1)[:, None]
        g = np.zeros((len(p), 3))
        g[:-1] -= u
        g[1:] += u
        col = np.zeros_like(x)
        np.add.at(col, p, g * (robot.EA[i] * L / L0[i] ** 2))
        b[:, i] = col.reshape(-1)
    if cable_ea is not None:
        b[:, t] = _cable_force_per_EA(robot, x, cable_ea).reshape(-1)
    dx = np.zeros((x.size, cols))
    if b.any():
        try:
            dx[free] = splu(K.tocsc()).solve(b[free])
        except RuntimeError:                           # singular: a mechanism at this state
            dx[free] = np.linalg.lstsq(K.toarray(), b[free], rcond=None)[0]
    J = np.zeros((5, cols))
    for c in range(cols):
        step = dx[:, c].reshape(x.shape)
        big = float(np.abs(step).max())
        if big > 0.0:
            h = 1e-6 * robot.height / big              # a small displacement along the column
            J[:, c] = (robot.pose_vector(x + h * step) - robot.pose_vector(x - h * step)) / (2 * h)
    return J


# ------------------------------------------------------------------------------------ the model
class ForwardModel:
    """Motor steps (or tendon lengths) of a log's rows -> the robot's relaxed poses, for trial parameters.

    Parameters
    ----------
    robot
        The nominal robot (``kinematics.robot``): its structure, goals, tendons, EA and pretension.
    commands
        (m, t): each row's motor positions in steps (``kind="steps"``) or tendon length changes in
        metres (``kind="dL"``), counted from the motors' zero.
    steps_per_turn
        ``steps_per_rev * microsteps`` of the winders.
    winder_radius
        The nominal drum radius (m), the default initial value.

    ``values`` everywhere is a mapping of parameter name (:func:`parameter_names`) to its value in SI
    units; names left out take their :attr:`nominal` values.
    """

    def __init__(self, robot: TendonRobot, commands: Any, *, kind: str = "steps", steps_per_turn: int = 3200,
                 winder_radius: float = 0.01, max_solvers: int = 6):
        if not isinstance(robot, TendonRobot):
            raise ValueError(f"input 'robot': expected a robot from kinematics.robot, got {type(robot).__name__}")
        if kind not in ("steps", "dL"):
            raise ValueError(f"kind must be 'steps' or 'dL', got {kind!r}")
        u = np.asarray(commands, float)
        if u.ndim != 2 or u.shape[1] != robot.tendon_count:
            raise ValueError(f"commands: expected rows of {robot.tendon_count} tendon commands (the robot's "
                             f"tendons), got shape {u.shape}")
        if not (steps_per_turn >= 1 and winder_radius > 0):
            raise ValueError("steps_per_turn must be >= 1 and winder_radius > 0")
        self.robot = robot
        self.commands = u
        self.kind = kind
        self.steps_per_turn = int(steps_per_turn)
        self.names = parameter_names(robot.tendon_count)
        self._cable_EA0 = _try_cable_EA(robot)
        self._tendon_EA0 = float(np.mean(robot.EA))
        self.nominal: dict[str, float] = {"winder_radius": float(winder_radius), "pretension": robot.pretension,
                                          **{f"offset{i}": 0.0 for i in range(1, robot.tendon_count)},
                                          "cable_EA": self._cable_EA0, "tendon_EA": self._tendon_EA0}
        self._solvers: OrderedDict[tuple[float, float], RobotSolver] = OrderedDict()
        self._max_solvers = int(max_solvers)
        self._points: list[np.ndarray | None] = [None] * len(u)
        self._states: tuple[tuple, list[RobotState]] | None = None
        self.solves = 0

    @property
    def rows(self) -> int:
        return len(self.commands)

    def full(self, values: Mapping[str, float] | None = None) -> dict[str, float]:
        """Every parameter's value: ``values`` over the nominal ones (unknown names are an error)."""
        out = dict(self.nominal)
        values = dict(values or {})
        o0 = values.pop("offset0", None)                 # derived (a fit's output): accepted when consistent
        for k, v in values.items():
            if k not in out:
                raise ValueError(f"unknown parameter {k!r} (known: {', '.join(self.names)})")
            out[k] = float(v)
        if o0 is not None:
            others = sum(out[f"offset{i}"] for i in range(1, self.robot.tendon_count))
            if abs(float(o0) + others) > 1e-12:
                raise ValueError(f"offset0 is minus the sum of the other offsets ({-others:.6g} m), got {o0}")
        if self.kind == "dL" and out["winder_radius"] != self.nominal["winder_radius"]:
            raise ValueError("the log gives tendon lengths (dL0..), not steps: the winder radius does not enter")
        return out

    # -- steps -> dL ------------------------------------------------------------------------------
    def offsets(self, values: Mapping[str, float]) -> np.ndarray:
        """(t,) routing offsets: offset1.. as given, tendon 0's minus their sum (zero mean)."""
        v = self.full(values)
        o = np.array([0.0] + [v[f"offset{i}"] for i in range(1, self.robot.tendon_count)])
        o[0] = -o[1:].sum()
        return o

    def dL(self, values: Mapping[str, float] | None = None) -> np.ndarray:
        """(m, t) tendon length changes (m, the model's convention) of every row."""
        v = self.full(values)
        u = self.commands * (2 * math.pi * v["winder_radius"] / self.steps_per_turn) if self.kind == "steps" \
            else self.commands
        return u - v["pretension"] + self.offsets(v)

    def _ddL(self, name: str) -> np.ndarray:
        """(m, t) d(dL)/d(parameter) of a dL-type parameter."""
        t = self.robot.tendon_count
        if name == "winder_radius":
            return self.commands * (2 * math.pi / self.steps_per_turn)
        if name == "pretension":
            return np.full((self.rows, t), -1.0)
        k = int(name[6:])
        e = np.zeros(t)
        e[k], e[0] = 1.0, -1.0
        return np.broadcast_to(e, (self.rows, t))

    # -- dL -> pose -------------------------------------------------------------------------------
    def _solver(self, v: Mapping[str, float]) -> RobotSolver:
        ec, et = v["cable_EA"], v["tendon_EA"]
        if math.isnan(self._cable_EA0) != math.isnan(ec):
            raise ValueError("the robot's goals have no member labelled a cable: cable_EA cannot be set")
        if ec <= 0 or et <= 0:
            raise ValueError(f"cable_EA and tendon_EA must be > 0, got {ec:.4g} and {et:.4g} N")
        key = (1.0 if math.isnan(ec) else ec / self._cable_EA0, et / self._tendon_EA0)
        s = self._solvers.get(key)
        if s is None:
            robot = with_stiffness(self.robot, *key)
            s = self._solvers[key] = RobotSolver(robot, predict=False)
            while len(self._solvers) > self._max_solvers:
                self._solvers.popitem(last=False)
        else:
            self._solvers.move_to_end(key)
        return s

    def states(self, values: Mapping[str, float] | None = None) -> list[RobotState]:
        """The equilibrium of every row (each warm-started from that row's last one)."""
        v = self.full(values)
        key = tuple((k, None if math.isnan(x) else x) for k, x in sorted(v.items()))
        if self._states is not None and self._states[0] == key:
            return self._states[1]
        solver = self._solver(v)
        d = self.dL(v)
        out = []
        for k in range(self.rows):
            if self._points[k] is not None:
                solver.relaxation.warm_start(self._points[k])
            st = solver.solve(d[k])
            self.solves += 1
            if st.converged:
                self._points[k] = st.points
            out.append(st)
        self._states = (key, out)
        return out

    def poses(self, values: Mapping[str, float] | None = None) -> np.ndarray:
        """(m, 5) pose of every row: x, y, z (m), yaw alpha, pitch beta (rad), base frame."""
        return np.array([st.pose_vector for st in self.states(values)])

    def unconverged(self, values: Mapping[str, float] | None = None) -> list[int]:
        """Rows whose equilibrium did not converge (at these values)."""
        return [k for k, st in enumerate(self.states(values)) if not st.converged]

    def jacobian(self, values: Mapping[str, float] | None, names: Sequence[str]) -> np.ndarray:
        """(m, 5, n) d(pose)/d(parameter) of every row (SI units per SI unit), analytically (module docstring)."""
        v = self.full(values)
        for n in names:
            if n not in v:
                raise ValueError(f"unknown parameter {n!r} (known: {', '.join(self.names)})")
        states = self.states(v)
        solver = self._solver(v)
        robot = solver.robot
        ddl = {n: self._ddL(n) for n in names if n not in ("cable_EA", "tendon_EA")}
        cable = "cable_EA" in names
        out = np.zeros((self.rows, 5, len(names)))
        for k, st in enumerate(states):
            # the solver's tangent stiffness is of its current goals: make this row's tendons the current ones
            solver.relaxation.set_goals(list(robot.goals) + [robot.tendon_goal(st.dL)])
            J = _row_jacobian(solver, st, v["cable_EA"] if cable else None)      # 5 x (t [+ 1])
            Jd = J[:, :robot.tendon_count]
            for c, n in enumerate(names):
                if n in ddl:
                    out[k, :, c] = Jd @ ddl[n][k]
                elif n == "tendon_EA":
                    L, L0 = st.tendon_lengths, robot.rest0 + st.dL
                    out[k, :, c] = Jd @ (-(L - L0) * L0 / (L * v["tendon_EA"]))
                else:
                    out[k, :, c] = J[:, -1]
        return out

    # -- the calibrated robot ---------------------------------------------------------------------
    def calibrated_robot(self, values: Mapping[str, float], zero: str = "neutral", name: str = "") -> TendonRobot:
        """The robot with these values built in: its goals' cable EA and its tendons' EA, the routing offsets
        in its tendons' rest lengths at dL = 0 (``rest0 + o``), and the pretension.

        ``zero`` says where the log's motors were zeroed: ``"neutral"`` (at the stiffness state, after
        tensioning: ``p`` is its pretension, the robot's neutral command is ``-p`` and a log's row is the
        command ``-p + u``), or ``"taut"`` (at the form-found lengths, as ``actuator.winder`` counts steps
        of the model's dL: ``p`` is a common length error, built into the rest lengths with the offsets,
        the robot keeps its pretension and a row is the command ``u``).  Either way the robot's
        equilibrium for a row's command is the model's pose of that row.  It carries no neutral
        equilibrium (:func:`~flowgraph_nodes.robot.equilibrium.equilibrate` adds one).
        """
        if zero not in ("neutral", "taut"):
            raise ValueError(f"zero must be 'neutral' or 'taut', got {zero!r}")
        v = self.full(values)
        solver = self._solver(v)
        base = solver.robot
        o = self.offsets(v)
        p = v["pretension"]
        rest0 = np.array(base.rest0) + (o if zero == "neutral" else o - p)
        if np.any(rest0 <= 0):
            raise ValueError("the fitted offsets leave a tendon without length")
        rest0.flags.writeable = False
        pre = p if zero == "neutral" else self.robot.pretension
        lo, hi = base.travel
        if not lo <= -pre <= hi:
            raise ValueError(f"the fitted pretension {pre * 1e3:.4g} mm is outside the tendon travel "
                             f"[{lo * 1e3:.4g}, {hi * 1e3:.4g}] mm")
        return replace(base, rest0=rest0, pretension=float(pre), neutral_points=None,
                       name=name or (f"{base.name} (calibrated)" if base.name else "calibrated"))

    def row_commands(self, values: Mapping[str, float], zero: str = "neutral") -> np.ndarray:
        """(m, t) each row's command for :meth:`calibrated_robot` (``zero`` as there)."""
        v = self.full(values)
        u = self.dL(v) + v["pretension"] - self.offsets(v)              # the winder part alone
        return u - v["pretension"] if zero == "neutral" else u


def _try_cable_EA(robot: TendonRobot) -> float:
    """The robot's cable EA, NaN when it has no cables."""
    try:
        return cable_EA(robot)
    except ValueError:
        return math.nan
