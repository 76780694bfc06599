"""The tendon-driven tensegrity robot as a value: its structure, tendons, limits and pose geometry.

Design
------
:class:`TendonRobot` is a plain, immutable value (it flows along wires): a form-found
:class:`~flowgraph_nodes.structure.model.Structure`, the goals that simulate it (its members
and supports, plus any loads), the tendon paths (anchor on the base plate,
through an eyelet on every plate, to the end plate), the tendons' EA, the
stiffness state (``pretension``) and the limits (tendon travel, cable strain).
Its arrays are read-only and what is derived from them (the base frame, the
anchors' angles, the height, the tendon labels) is computed once, when it is
made.  Solving it changes nothing in it: the warm-started solvers
(:mod:`flowgraph_nodes.robot.equilibrium`) belong to the nodes that use them.  The one
equilibrium a robot may carry is its neutral one (``neutral_points``, set by
:func:`~flowgraph_nodes.robot.equilibrium.equilibrate` when ``kinematics.robot``
makes it), where every solver of it starts.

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

The equilibria, their linearisation and the simulated inverse kinematics are in
:mod:`flowgraph_nodes.robot.equilibrium` and :mod:`flowgraph_nodes.robot.ik`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ..solver import Goal, Tendon, flatten_goals
from ..structure.model import Structure

__all__ = ["TendonRobot", "Pose", "PosedRobot", "default_tendon_paths", "newell_normal", "pose_angles"]


# ---------------------------------------------------------------------------------------- geometry
def newell_normal(points: np.ndarray) -> np.ndarray:
    """Unit normal of a polygon (k x 3, in order) by Newell's method: right-handed with the ring order.

    >>> newell_normal([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]).tolist()
    [0.0, 0.0, 1.0]
    """
    p = np.asarray(points, float)
    q = np.concatenate([p[1:], p[:1]])
    d, s = p - q, p + q
    n = np.array([d[:, 1] @ s[:, 2], d[:, 2] @ s[:, 0], d[:, 0] @ s[:, 1]])
    norm = math.sqrt(float(n @ n))
    if norm == 0.0:
        raise ValueError("a plate's nodes are collinear: it has no normal")
    return n / norm


def pose_angles(normal: np.ndarray) -> tuple[float, float, float, float]:
    """(tilt theta, direction phi, yaw alpha, pitch beta) in radians of a unit axis in the base frame.

    >>> [round(math.degrees(v), 6) for v in pose_angles([0.0, math.sin(0.1), math.cos(0.1)])]
    [5.729578, 90.0, 0.0, 5.729578]
    """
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


def _frozen(a: Any, dtype: Any = float) -> np.ndarray:
    """A read-only copy."""
    out = np.array(a, dtype)
    out.flags.writeable = False
    return out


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


# --------------------------------------------------------------------------- building a robot, in steps
def _node_indices(structure: Structure, values: Sequence[int | str], port: str) -> np.ndarray:
    """Node names or indices -> indices; the message names the port."""
    n = len(structure.positions)
    out = []
    for v in values:
        if isinstance(v, str):
            try:
                out.append(structure.index(v))
            except KeyError:
                raise ValueError(f"input '{port}': no node named {v!r}") from None
        else:
            if not 0 <= int(v) < n:
                raise ValueError(f"input '{port}': node {v} does not exist (there are {n})")
            out.append(int(v))
    return np.asarray(out, np.int64)


def _member_goals(structure: Structure, goals: Sequence[Goal] | None) -> tuple[Goal, ...]:
    """The goals simulating the structure (default: its members and supports), without tendons."""
    if goals is None:
        from ..solver import from_structure
        goals = from_structure(structure, {}, math.nan, math.inf)["goals"]
    goals = tuple(flatten_goals(list(goals)))
    if any(isinstance(g, Tendon) for g in goals):
        raise ValueError("input 'goals': the robot makes its own tendon goals; leave goals.tendon out")
    return goals


def _tendon_paths(structure: Structure, paths: Sequence[Sequence[int | str]] | None, count: int) -> list[np.ndarray]:
    """The given paths (names or indices), or the default routing of ``count`` tendons."""
    if paths is None or len(paths) == 0:
        plist = [np.asarray(p, np.int64) for p in default_tendon_paths(structure, count)]
    else:
        plist = [_node_indices(structure, p if not isinstance(p, str) else [p], "paths") for p in paths]
    for t, p in enumerate(plist):
        if len(p) < 2:
            raise ValueError(f"input 'paths': tendon {t} needs at least 2 nodes, got {len(p)}")
    return plist


def _plates(structure: Structure, end_plate: Sequence[int | str] | None,
            base_plate: Sequence[int | str] | None) -> tuple[np.ndarray, np.ndarray]:
    """End and base plate nodes: as given, else the structure's (its meta, else its last and first plates)."""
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
    return _node_indices(structure, end_plate, "end_plate"), _node_indices(structure, base_plate, "base_plate")


def _checked_limits(EA: float | Sequence[float], count: int, pretension: float, travel: Sequence[float],
                    strain_limit: float) -> tuple[np.ndarray, tuple[float, float]]:
    """Each tendon's EA and the travel [min, max], validated with the pretension and the strain limit."""
    ea = np.broadcast_to(np.asarray(EA, float), (count,)).copy()
    if np.any(~np.isfinite(ea)) or np.any(ea <= 0):
        raise ValueError(f"input 'EA': tendon axial stiffness must be > 0, got {ea.tolist()}")
    lo, hi = (float(v) for v in travel)
    if not lo < hi:
        raise ValueError(f"input 'travel': expected [min, max] with min < max, got {[lo, hi]}")
    if not lo <= -pretension <= hi:
        raise ValueError(f"input 'pretension': {pretension} m is outside the tendon travel {[lo, hi]}")
    if not strain_limit > 0:
        raise ValueError(f"input 'strain_limit': must be > 0, got {strain_limit}")
    return ea, (lo, hi)


def _base_frame(x: np.ndarray, bp: np.ndarray, ep: np.ndarray,
                anchor0: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(origin, axes, end plate in ring order): the base plate's centroid, z toward the end plate,
    x toward tendon 0's anchor; the end plate sorted so that its Newell normal follows z."""
    origin = x[bp].mean(0)
    z = newell_normal(x[_ring_order(x, bp, x[ep].mean(0) - origin, origin)])
    if z @ (x[ep].mean(0) - origin) < 0:
        z = -z
    ax = x[anchor0] - origin
    ax = ax - z * (ax @ z)
    if np.linalg.norm(ax) < 1e-12:
        ax = np.array([1.0, 0, 0]) - z * z[0]
    ax /= np.linalg.norm(ax)
    axes = np.array([ax, np.cross(z, ax), z])
    return origin, axes, np.asarray(_ring_order(x, ep, z, x[ep].mean(0)), np.int64)


# ------------------------------------------------------------------------------------------ robot
@dataclass(frozen=True, eq=False)
class TendonRobot:
    """A tendon-driven robot: structure + member goals + tendons + stiffness state + limits (a value).

    Immutable: its arrays are read-only, and ``anchors``, ``height`` and ``tendon_labels`` are
    derived once when it is made (also by :func:`dataclasses.replace`).  Make one with :meth:`build`.
    """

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
    # the neutral equilibrium (read-only), where every solver starts; None: the form-found positions
    neutral_points: np.ndarray | None = field(default=None, repr=False)
    # derived, once: the anchors' angles about the primary axis (rad, from base x) and mean distance from it (m)
    anchors: tuple[np.ndarray, float] = field(init=False, repr=False)
    # the distance from the base to the end plate in the form-found structure (m; scales angle errors)
    height: float = field(init=False, repr=False)
    tendon_labels: tuple[str, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731  (frozen: set once, here)
        x = np.asarray(self.structure.positions)
        a = self.to_base(x[[int(p[0]) for p in self.paths]])
        set_("anchors", (_frozen(np.arctan2(a[:, 1], a[:, 0])), float(np.mean(np.hypot(a[:, 0], a[:, 1])))))
        set_("height", float(np.linalg.norm(self.pose(x).position)))
        names = self.structure.names
        set_("tendon_labels", tuple(f"tendon {t} {names[int(p[0])]}-{names[int(p[-1])]}"
                                    for t, p in enumerate(self.paths)))
        if self.neutral_points is not None:
            pts = _frozen(self.neutral_points)                  # a copy: no one else holds it
            if pts.shape != x.shape:
                raise ValueError(f"neutral_points: expected {x.shape[0]} x 3 positions, got shape {pts.shape}")
            set_("neutral_points", pts)

    @classmethod
    def build(cls, structure: Structure, goals: Sequence[Goal] | None = None, *,
              paths: Sequence[Sequence[int | str]] | None = None, tendons: int = 3, EA: float | Sequence[float] = 500.0,
              pretension: float = 0.0, travel: Sequence[float] = (-0.05, 0.05), strain_limit: float = math.inf,
              end_plate: Sequence[int | str] | None = None, base_plate: Sequence[int | str] | None = None,
              tool_offset: float = 0.0, name: str = "") -> "TendonRobot":
        """Assemble a robot; ``goals`` default to the structure's members and supports.

        It carries no equilibrium: :func:`~flowgraph_nodes.robot.equilibrium.equilibrate` adds the
        neutral one (``kinematics.robot`` does), so that every solver of it starts there.
        """
        if not isinstance(structure, Structure):
            raise ValueError(f"input 'structure': expected a Structure, got {type(structure).__name__}")
        x = np.asarray(structure.positions, float)
        goals = _member_goals(structure, goals)
        plist = _tendon_paths(structure, paths, tendons)
        ep, bp = _plates(structure, end_plate, base_plate)
        ea, (lo, hi) = _checked_limits(EA, len(plist), pretension, travel, strain_limit)
        origin, axes, ep_sorted = _base_frame(x, bp, ep, int(plist[0][0]))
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
        return Tendon(list(self.paths), rest, self.EA, labels=list(self.tendon_labels))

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

    def cable_mask(self) -> np.ndarray:
        return np.array([k == "cable" for k in self.structure.kinds])


@dataclass(frozen=True, eq=False)
class PosedRobot:
    """A robot at one equilibrium, for viewers: its members where that equilibrium puts them, and its
    tendons along their paths, coloured by strain (``flowgraph studio`` draws it).

    Compared by identity (``eq=False``): a new equilibrium is a new value, an unchanged one the same.
    """

    robot: TendonRobot
    points: np.ndarray
    tendon_strains: np.ndarray | None = None

    def flowgraph_preview(self) -> dict[str, Any]:
        """The structure's geometry (:meth:`Structure.flowgraph_preview`) plus one segment per tendon
        span, its value the tendon's strain dL / L."""
        geom = self.robot.structure.with_positions(self.points).flowgraph_preview()
        strains = [None] * self.robot.tendon_count if self.tendon_strains is None else \
            [float(v) if math.isfinite(v) else None for v in np.asarray(self.tendon_strains, float).tolist()]
        for path, value in zip(self.robot.paths, strains):
            p = path.tolist()
            geom["segments"] += [{"a": a, "b": b, "kind": "tendon", "value": value} for a, b in zip(p, p[1:])]
        return geom
