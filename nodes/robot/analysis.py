"""Analysis nodes (``analysis.*``): the paper's results computed from the physical robot model.

All of them take a :class:`~flowgraph_nodes.robot.model.TendonRobot` (from ``kinematics.robot``)
and solve its equilibria with the static solver (see :mod:`flowgraph_nodes.robot.model` for the
conventions: dL from the form-found rest lengths, the base frame, yaw alpha and
pitch beta).  Angles at the ports are in degrees.  Each node keeps its own warm-started
solver (a :class:`~flowgraph_nodes.robot.equilibrium.SolverCache` made in ``setup()``), and each
sweep or report runs with one BLAS thread (its matrices are small; see
:func:`~flowgraph_nodes.solver.single_threaded_blas`).

* ``analysis.strain_sweep``: a grid of configurations (alpha, beta); each is
  solved (simulated IK to that orientation, or the constant-curvature command
  relaxed) and the strain eps = dL / L of every tendon and cable recorded, as
  the paper's strain figure does; written to CSV, with a progress bar on a
  terminal.  Solved in serpentine order so each equilibrium warm-starts from
  its neighbour.
* ``analysis.stiffness``: the tangent stiffness at an equilibrium (material
  plus geometric: the Hessian of the energy over free coordinates), its
  smallest eigenvalues and modes, and the end plate's compliance; the
  stiffness state is the robot's tendon pretension.
* ``analysis.compare_stiffness``: two such reports side by side, with ratios.
* ``analysis.workspace``: the range of motion of a stiffness state.  Bending
  commands at the state's pretension, dL_i = -p - m cos(psi - sigma_i) (a
  differential pull of magnitude m toward direction psi, sigma_i the tendon
  anchors' angles), are swept along rays in psi out to the tendon travel
  limit, stopping where a cable would exceed the strain limit; the reach
  distance (largest distance of the end effector from the base centre),
  working radius (largest distance from the primary axis) and the largest
  tilt from the primary axis are reported as a table, and the samples as a
  value for ``plot.workspace``.
"""
from __future__ import annotations

import csv
import math
import os
import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flowgraph.atomic import atomic_path
from flowgraph.node import Input, Node, Output, Param

from flowgraph.progress import Progress
from ..solver import single_threaded_blas
from . import chunks as chunks_mod
from .equilibrium import RobotSolver, RobotState, SolverCache
from .ik import inverse
from .model import TendonRobot

__all__ = ["StiffnessReport", "Workspace", "stiffness_report", "sample_workspace", "strain_sweep"]

_ROBOT = Input(type=TendonRobot, doc="the robot (kinematics.robot)")


def _write_csv(path: str, header: list[str], rows: np.ndarray) -> None:
    """Atomically: a failed write leaves the previous file."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for r in rows:
            w.writerow([f"{v:.9g}" for v in r])


def _grid(spec: Any, name: str) -> np.ndarray:
    """[min, max, count] or an explicit list of values (degrees)."""
    v = np.asarray(spec, float).reshape(-1)
    if v.size == 3 and float(v[2]).is_integer() and v[2] >= 1 and v[1] >= v[0]:
        return np.linspace(v[0], v[1], int(v[2]))
    if v.size == 0 or not np.all(np.isfinite(v)):
        raise ValueError(f"param '{name}': expected [min, max, count] or a list of angles (deg), got {spec!r}")
    return v


# ------------------------------------------------------------------------------------ strain sweep
@dataclass
class SweepResult:
    alpha: np.ndarray          # (K,) deg
    beta: np.ndarray           # (K,) deg
    strains: np.ndarray        # (K, C)
    labels: list[str]
    dL: np.ndarray             # (K, t) m
    reachable: np.ndarray      # (K,) bool
    angle_error: np.ndarray    # (K,) deg


def _member_columns(robot: TendonRobot, members: str) -> tuple[np.ndarray, np.ndarray | None, list[str]]:
    """(member indices, averaging matrix or None, column labels) of the members a sweep records."""
    st = robot.structure
    groups = None
    if members in ("cables", "groups"):
        sel = np.flatnonzero(robot.cable_mask())
    elif members == "all":
        sel = np.arange(len(st.members))
    elif members == "none":
        sel = np.zeros(0, np.int64)
    else:
        raise ValueError(f"param 'members': expected 'cables', 'groups', 'all' or 'none', got {members!r}")
    if members == "groups":
        gnames = sorted({st.groups[i] for i in sel}, key=[st.groups[i] for i in sel].index)
        # (members x groups) averaging matrix: each group's mean strain
        groups = np.array([[st.groups[i] == g for g in gnames] for i in sel], float)
        groups /= groups.sum(0)
        return sel, groups, gnames
    names = st.member_names()
    return sel, None, [f"{st.groups[i]} {names[i]}" for i in sel]


def _strain_points(solver: RobotSolver, a: np.ndarray, b: np.ndarray, *, method: str, members: str,
                   progress: Progress | None, tendon_radius: float | None,
                   ik: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Solve the points (a[k], b[k]) (degrees) in this order, each warm-started from the last:
    (strains K x C, dL K x t, reachable K, angle error K)."""
    robot = solver.robot
    t = robot.tendon_count
    sel, groups, member_labels = _member_columns(robot, members)
    K = len(a)
    out = np.full((K, t + len(member_labels)), np.nan)
    dls = np.full((K, t), np.nan)
    ok = np.zeros(K, bool)
    err = np.full(K, np.nan)
    if method == "constant_curvature":
        sig, d = robot.anchors
        d = d if tendon_radius is None else tendon_radius
    elif method != "ik":
        raise ValueError(f"param 'method': expected 'ik' or 'constant_curvature', got {method!r}")
    start = None
    with single_threaded_blas():
        for k in range(K):
            ar, br = math.radians(a[k]), math.radians(b[k])
            if method == "ik":
                r = inverse(solver, angles=[ar, br], start=start, **ik)
                state, ok[k], u = r.state, r.reachable, r.dL
                start = u
            else:
                want = robot.neutral - d * (ar * np.cos(sig) + br * np.sin(sig))
                u = np.clip(want, *robot.travel)
                state = solver.solve(u)
                ok[k] = state.converged and not robot.travel_violation(want)
            err[k] = math.degrees(math.hypot(state.pose.alpha - ar, state.pose.beta - br))
            dls[k] = u
            out[k, :t] = state.tendon_strains
            ms = state.member_strains[sel]
            out[k, t:] = ms @ groups if groups is not None else ms
            if progress is not None:
                progress.update()
    return out, dls, ok, err


def _strain_chunk(item: tuple[TendonRobot, np.ndarray, np.ndarray, dict[str, Any]]) -> tuple[np.ndarray, ...]:
    """One chunk of a strain sweep on a worker: its own solver of the robot, its points in order."""
    robot, a, b, options = item
    return _strain_points(RobotSolver(robot), a, b, progress=None, **options)


def strain_sweep(solver: RobotSolver, alpha: np.ndarray, beta: np.ndarray, *, method: str = "ik",
                 members: str = "cables", progress: Progress | None = None, tendon_radius: float | None = None,
                 executor: Any = None, chunks: int | None = None, **ik: Any) -> SweepResult:
    """Solve every (alpha, beta) of the grid (degrees) and record tendon and member strains (eps = dL / L).

    The grid is solved in serpentine order (rows of alpha; each row starts next to where the last
    ended) so that each equilibrium warm-starts from its neighbour.  ``executor`` None: all of it
    here, by ``solver``.  An executor (or its spec, see :func:`flowgraph.executors.get_executor`):
    the serpentine path is cut into ``chunks`` equal contiguous pieces (default: chunks of decreasing
    size, :func:`~flowgraph_nodes.robot.chunks.guided`), each solved on a worker from its own warm
    start (:mod:`flowgraph_nodes.robot.chunks`), and put back in the same order; the results agree with the uncut sweep's to the IK's tolerance.
    """
    robot = solver.robot
    t = robot.tendon_count
    _, _, member_labels = _member_columns(robot, members)
    if method not in ("ik", "constant_curvature"):
        raise ValueError(f"param 'method': expected 'ik' or 'constant_curvature', got {method!r}")
    labels = [f"L{i + 1}" for i in range(t)] + list(member_labels)
    A, B = np.meshgrid(alpha, beta, indexing="ij")
    A[1::2] = A[1::2, ::-1]                 # serpentine: each row starts next to where the last ended
    B[1::2] = B[1::2, ::-1]
    a, b = A.reshape(-1), B.reshape(-1)
    options = {"method": method, "members": members, "tendon_radius": tendon_radius, "ik": dict(ik)}
    if executor is None:
        out, dls, ok, err = _strain_points(solver, a, b, progress=progress, **options)
    else:
        ex, owned = chunks_mod.resolve_executor(executor)
        try:
            parts = chunks_mod.plan(ex, len(a), chunks)
            items = [(robot, a[s].copy(), b[s].copy(), options) for s in parts]
            res = chunks_mod.run(ex, _strain_chunk, items, sizes=[s.stop - s.start for s in parts],
                                 progress=progress, what="strain sweep",
                                 describe=lambda i: _describe_points(a, b, parts[i]))
        finally:
            if owned:
                ex.close()
        C = len(labels)
        out = chunks_mod.concat([r[0] for r in res], (0, C))
        dls = chunks_mod.concat([r[1] for r in res], (0, t))
        ok = chunks_mod.concat([r[2] for r in res], (0,)).astype(bool)
        err = chunks_mod.concat([r[3] for r in res], (0,))
    return SweepResult(alpha=a, beta=b, strains=out, labels=labels, dL=dls, reachable=ok, angle_error=err)


def _describe_points(a: np.ndarray, b: np.ndarray, s: slice) -> str:
    """Which configurations a chunk holds: their indices and first and last (alpha, beta)."""
    return (f"configurations {s.start}..{s.stop - 1}, (alpha, beta) = ({a[s.start]:g}, {b[s.start]:g}) .. "
            f"({a[s.stop - 1]:g}, {b[s.stop - 1]:g}) deg")


_PROGRESS = Param("auto", type=str, choices=("auto", "on", "off"),
                  doc="progress on stderr: auto, a bar on a terminal (nothing in a log); on, a bar or, in a log, a "
                      "line every 10 s; off")


def _progress_enabled(choice: str) -> bool:
    return {"auto": sys.stderr.isatty(), "on": True, "off": False}[choice]


_EXECUTOR = Param("serial", type=str,
                  doc="where the sweep runs: serial (here, one warm-started path), processes[:N], dask[:N] or "
                      "tcp://HOST:PORT (a dask scheduler): the grid in chunks, each warm-started on a worker")


class _Executors:
    """A node's executor, opened for its spec on first use and kept until the spec changes or the node closes."""

    def __init__(self) -> None:
        self.spec: str | None = None
        self.executor: Any = None

    def get(self, spec: str) -> Any:
        """None for serial (the node solves the sweep itself), else the executor of ``spec``."""
        spec = (spec or "serial").strip()
        if spec == "serial":
            return None
        if self.executor is None or spec != self.spec:
            self.close()
            from flowgraph.executors import get_executor

            from flowgraph.errors import FlowgraphError

            try:
                self.executor = get_executor(spec)
            except (ValueError, ImportError, FlowgraphError) as e:
                raise ValueError(f"param 'executor': {e}") from e
            self.spec = spec
        return self.executor

    def close(self) -> None:
        if self.executor is not None:
            ex, self.executor, self.spec = self.executor, None, None
            ex.close()


def _chunk_failed(e: "chunks_mod.ChunkError") -> ValueError:
    return ValueError(str(e) + (f"\n{e.traceback.rstrip()}" if e.traceback else ""))


class StrainSweep(Node):
    """Sweep configurations (alpha, beta), solve each, record every tendon's and cable's strain eps = dL / L."""

    type_name = "analysis.strain_sweep"
    robot = _ROBOT
    alpha_range = Param([-20.0, 20.0, 9], type=list, unit="deg", doc="yaw values: [min, max, count] or a list")
    beta_range = Param([-20.0, 20.0, 9], type=list, unit="deg", doc="pitch values: [min, max, count] or a list")
    method = Param("ik", type=str, choices=("ik", "constant_curvature"),
                   doc="ik: simulated IK to each orientation; constant_curvature: its tendon command, relaxed")
    members = Param("cables", type=str, choices=("cables", "groups", "all", "none"),
                    doc="members recorded: every cable, each cable group's mean, every member, or none")
    path = Param("", type=str, doc="CSV file to write (relative to the graph file); empty: none")
    progress = _PROGRESS
    angle_tolerance = Param(0.1, type=float, unit="deg", doc="IK tolerance on the orientation")
    executor = _EXECUTOR

    alpha = Output(type=np.ndarray, unit="deg", doc="yaw of each configuration (K)")
    beta = Output(type=np.ndarray, unit="deg", doc="pitch of each configuration (K)")
    strains = Output(type=np.ndarray, doc="K x C strains: tendons L1..Lt, then the members")
    labels = Output(type=list, doc="C column names")
    dL = Output(type=np.ndarray, unit="m", doc="K x t tendon commands")
    reachable = Output(type=np.ndarray, doc="K booleans: the orientation was reached within the limits")
    file = Output(type=str, doc="absolute path of the CSV ('' if none)")
    summary = Output(type=str, doc="range of each tendon's strain, and how many were reachable")

    def setup(self) -> None:
        self.solvers = SolverCache()
        self.executors = _Executors()

    def close(self) -> None:
        self.executors.close()

    def compute(self, robot: TendonRobot) -> dict[str, Any]:
        p = self.params
        a, b = _grid(p["alpha_range"], "alpha_range"), _grid(p["beta_range"], "beta_range")
        solver = self.solvers.get(robot)
        executor = self.executors.get(p["executor"])
        enabled = _progress_enabled(p["progress"])
        with Progress(len(a) * len(b), f"{self.id or 'strain_sweep'}", enabled=enabled) as bar:
            try:
                res = strain_sweep(solver, a, b, method=p["method"], members=p["members"], progress=bar,
                                   angle_tolerance=math.radians(p["angle_tolerance"]), executor=executor)
            except chunks_mod.ChunkError as e:
                raise _chunk_failed(e) from None
        filename = ""
        if p["path"]:
            filename = os.path.abspath(os.path.join(self.base_dir, os.path.expanduser(p["path"])))
            header = (["alpha_deg", "beta_deg", "reachable", "angle_error_deg"]
                      + [f"dL_L{i + 1}_m" for i in range(robot.tendon_count)] + ["eps_" + s.replace(" ", "_") for s in res.labels])
            rows = np.column_stack([res.alpha, res.beta, res.reachable.astype(float), res.angle_error, res.dL,
                                    res.strains])
            _write_csv(filename, header, rows)
        n_un = int((~res.reachable).sum())
        if n_un:
            self.warn(f"{n_un} of {len(res.alpha)} configurations are outside the workspace (their strains are "
                      "those of the nearest pose)")
        t = robot.tendon_count
        lines = [f"{len(res.alpha)} configurations, {len(res.alpha) - n_un} reachable"]
        for i in range(t):
            col = res.strains[:, i]
            lines.append(f"  eps L{i + 1}: {np.nanmin(col):+.4f} .. {np.nanmax(col):+.4f}")
        if res.strains.shape[1] > t:
            cab = res.strains[:, t:]
            lines.append(f"  cables: {np.nanmin(cab):+.4f} .. {np.nanmax(cab):+.4f}")
        return {"alpha": res.alpha, "beta": res.beta, "strains": res.strains, "labels": res.labels, "dL": res.dL,
                "reachable": res.reachable, "file": filename, "summary": "\n".join(lines)}


# -------------------------------------------------------------------------------------- stiffness
@dataclass
class StiffnessReport:
    """Tangent stiffness of one equilibrium (a stiffness state) and the end plate's compliance."""

    name: str
    pretension: float
    matrix: Any                    # scipy CSR, free coordinates
    free: np.ndarray
    eigenvalues: np.ndarray        # smallest first (N/m)
    modes: np.ndarray              # (k, N, 3), unit norm
    compliance: np.ndarray         # 3 x 3, m/N, base frame
    asymmetry: float               # max |K - K^T| / max |K|
    tendon_tensions: np.ndarray

    @property
    def stable(self) -> bool:
        """Positive definite (to round-off relative to the largest eigenvalue): a stable equilibrium."""
        return bool(self.eigenvalues[0] > -1e-9 * max(1.0, float(abs(self.eigenvalues).max())))

    @property
    def end_stiffness(self) -> np.ndarray:
        """N/m per base axis: 1 / compliance diagonal."""
        return 1.0 / np.diag(self.compliance)

    def __str__(self) -> str:
        c = np.diag(self.compliance) * 1000.0
        k = self.end_stiffness
        return "\n".join([
            f"stiffness state {self.name or '-'} (pretension {self.pretension * 1000:.3g} mm)",
            f"  {len(self.free)} free coordinates, {'stable (positive definite)' if self.stable else 'NOT stable'}",
            "  smallest eigenvalues (N/m): " + ", ".join(f"{v:.4g}" for v in self.eigenvalues[:6]),
            f"  end plate compliance x, y, z (mm/N): {c[0]:.4g}, {c[1]:.4g}, {c[2]:.4g}",
            f"  end plate stiffness x, y, z (N/m): {k[0]:.4g}, {k[1]:.4g}, {k[2]:.4g}",
            "  tendon tensions (N): " + ", ".join(f"{v:.4g}" for v in self.tendon_tensions),
        ])


def stiffness_report(solver: RobotSolver, state: RobotState, modes: int = 6, name: str = "") -> StiffnessReport:
    """Eigen-analysis of the tangent stiffness at ``state`` and the end plate compliance."""
    with single_threaded_blas():
        K, free = solver.stiffness(state)
        Kd = K.toarray()
        scale = max(float(np.abs(Kd).max()), 1e-300)
        asym = float(np.abs(Kd - Kd.T).max()) / scale
        w, V = np.linalg.eigh(0.5 * (Kd + Kd.T))      # small (3N <= a few thousand): dense is exact and fast
        compliance = solver.compliance(state)
    k = min(modes, len(w))
    n = state.points.shape[0]
    full = np.zeros((k, 3 * n))
    full[:, free] = V[:, :k].T
    return StiffnessReport(name=name, pretension=solver.robot.pretension, matrix=K, free=free, eigenvalues=w,
                           modes=full.reshape(k, n, 3), compliance=compliance, asymmetry=asym,
                           tendon_tensions=state.tendon_tensions.copy())


class Stiffness(Node):
    """Tangent stiffness (material + geometric) at equilibrium: eigenvalues, modes, end-plate compliance."""

    type_name = "analysis.stiffness"
    robot = _ROBOT
    dL = Input(None, access="list", unit="m", doc="tendon command; default: the robot's stiffness state (neutral)")
    mode_count = Param(6, type=int, doc="how many of the softest modes to output")
    name = Param("", type=str, doc="the state's name in reports (default: the robot's)")

    report = Output(type=StiffnessReport, doc="everything, for analysis.compare_stiffness")
    eigenvalues = Output(type=np.ndarray, unit="N/m", doc="all eigenvalues, smallest first")
    modes = Output(type=np.ndarray, doc="mode_count x N x 3 softest modes (unit vectors)")
    compliance = Output(type=np.ndarray, unit="m/N", doc="3 x 3 end plate compliance (base frame)")
    end_stiffness = Output(type=np.ndarray, unit="N/m", doc="1 / compliance per axis x, y, z")
    stable = Output(type=bool, doc="positive definite: a stable equilibrium")
    text = Output(type=str, doc="a readable report")

    def setup(self) -> None:
        self.solvers = SolverCache()

    def compute(self, robot: TendonRobot, dL: Any) -> dict[str, Any]:
        solver = self.solvers.get(robot)
        command = robot.command_or_neutral(dL)
        state = solver.solve(command)
        if not state.converged:
            self.warn(f"equilibrium not converged (residual {state.result.residual:.3g} N): the stiffness is approximate")
        rep = stiffness_report(solver, state, self.params["mode_count"], self.params["name"] or robot.name)
        if not rep.stable:
            self.warn(f"the equilibrium is not stable: smallest eigenvalue {rep.eigenvalues[0]:.4g} N/m")
        return {"report": rep, "eigenvalues": rep.eigenvalues, "modes": rep.modes, "compliance": rep.compliance,
                "end_stiffness": rep.end_stiffness, "stable": rep.stable, "text": str(rep)}


class CompareStiffness(Node):
    """Two stiffness states side by side: end-plate stiffness per axis, softest eigenvalue, and their ratios."""

    type_name = "analysis.compare_stiffness"
    a = Input(type=StiffnessReport, doc="first state (e.g. high stiffness)")
    b = Input(type=StiffnessReport, doc="second state (e.g. low stiffness)")

    table = Output(type=str, doc="a text table")
    ratio = Output(type=np.ndarray, doc="end-plate stiffness a / b per axis x, y, z")

    def compute(self, a: StiffnessReport, b: StiffnessReport) -> dict[str, Any]:
        for port, r in (("a", a), ("b", b)):
            if not isinstance(r, StiffnessReport):
                raise ValueError(f"input '{port}': expected a report from analysis.stiffness, got {type(r).__name__}")
        na, nb = a.name or "a", b.name or "b"
        ka, kb = a.end_stiffness, b.end_stiffness
        w = max(len(na), len(nb), 10)
        rows = [f"{'':<28} {na:>{w}} {nb:>{w}} {'ratio':>8}",
                f"{'pretension (mm)':<28} {a.pretension * 1e3:>{w}.3g} {b.pretension * 1e3:>{w}.3g} {'':>8}"]
        for i, ax in enumerate("xyz"):
            rows.append(f"{'end stiffness ' + ax + ' (N/m)':<28} {ka[i]:>{w}.4g} {kb[i]:>{w}.4g} {ka[i] / kb[i]:>8.3g}")
        e0a, e0b = a.eigenvalues[0], b.eigenvalues[0]
        rows.append(f"{'softest eigenvalue (N/m)':<28} {e0a:>{w}.4g} {e0b:>{w}.4g} {e0a / e0b if e0b else math.inf:>8.3g}")
        ta, tb = float(np.mean(a.tendon_tensions)), float(np.mean(b.tendon_tensions))
        rows.append(f"{'mean tendon tension (N)':<28} {ta:>{w}.4g} {tb:>{w}.4g} {ta / tb if tb else math.inf:>8.3g}")
        return {"table": "\n".join(rows), "ratio": ka / kb}


# -------------------------------------------------------------------------------------- workspace
@dataclass
class Workspace:
    """The sampled range of motion of one stiffness state (metres, degrees, base frame)."""

    name: str
    pretension: float
    tips: np.ndarray               # (K, 3)
    tilts: np.ndarray              # (K,) deg
    dL: np.ndarray                 # (K, t)
    reach: float
    radius: float
    angle: float
    neutral_tip: np.ndarray
    rejected: int = 0
    base: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "tips": self.tips, "tilts": self.tilts, "base": self.base, "reach": self.reach,
                "radius": self.radius, "angle": self.angle}

    def row(self) -> str:
        return (f"{self.name or '-':<16} {self.pretension * 1000:>9.3g} {self.reach * 1000:>9.1f} "
                f"{self.radius * 1000:>9.1f} {self.angle:>9.1f} {len(self.tips):>7d}")

    HEADER = f"{'state':<16} {'pre mm':>9} {'reach mm':>9} {'radius mm':>9} {'angle deg':>9} {'samples':>7}"


def _workspace_rays(solver: RobotSolver, directions: int, js: Any, steps: int,
                    progress: Progress | None) -> tuple[list[np.ndarray], list[float], list[np.ndarray], int]:
    """Rays j in ``js`` (of ``directions`` around the axis), each from the neutral pose out to the
    limits: (tips, tilts, commands, rejected samples)."""
    robot = solver.robot
    lo, hi = robot.travel
    sig = robot.anchors[0]
    p0 = robot.neutral
    tips: list[np.ndarray] = []
    tilts: list[float] = []
    cmds: list[np.ndarray] = []
    rejected = 0
    with single_threaded_blas():
        for j in js:
            psi = 2 * math.pi * j / directions
            c = -np.cos(psi - sig)                      # dL per metre of pull magnitude
            # largest magnitude keeping every tendon within its travel
            with np.errstate(divide="ignore"):
                lim = np.where(c < 0, (lo - p0) / c, np.where(c > 0, (hi - p0) / c, np.inf))
            mmax = float(lim.min())
            solver.solve(p0)                            # each ray starts from the neutral pose
            for m in np.linspace(mmax / steps, mmax, steps):
                st = solver.solve(p0 + m * c)
                if st.max_cable_strain > robot.strain_limit or not st.converged:
                    rejected += steps - int(round(m / mmax * steps)) + 1
                    break
                tips.append(st.pose.position)
                tilts.append(math.degrees(st.pose.tilt))
                cmds.append(p0 + m * c)
                if progress is not None:
                    progress.update()
    return tips, tilts, cmds, rejected


def _workspace_chunk(item: tuple[TendonRobot, int, list[int], int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """One chunk of rays on a worker: its own solver of the robot."""
    robot, directions, js, steps = item
    tips, tilts, cmds, rejected = _workspace_rays(RobotSolver(robot), directions, js, steps, None)
    t = robot.tendon_count
    return (np.array(tips).reshape(-1, 3), np.array(tilts, float), np.array(cmds).reshape(-1, t), rejected)


def sample_workspace(solver: RobotSolver, *, directions: int = 24, steps: int = 10,
                     progress: Progress | None = None, name: str = "", executor: Any = None,
                     chunks: int | None = None) -> Workspace:
    """Sweep differential pulls along rays in the bending plane out to the travel and strain limits.

    Every ray starts from the neutral pose.  ``executor`` None: all of them here, by ``solver``; an
    executor (or its spec): the rays in ``chunks`` equal contiguous groups (default: groups of
    decreasing size, :func:`~flowgraph_nodes.robot.chunks.guided`), each solved on a worker
    (:mod:`flowgraph_nodes.robot.chunks`), put back in order.
    """
    robot = solver.robot
    p0 = robot.neutral
    with single_threaded_blas():
        neutral = solver.solve(p0)
    tips, tilts, cmds = [neutral.pose.position], [math.degrees(neutral.pose.tilt)], [p0]
    if executor is None:
        more_tips, more_tilts, more_cmds, rejected = _workspace_rays(solver, directions, range(directions), steps,
                                                                     progress)
        tips += more_tips
        tilts += more_tilts
        cmds += more_cmds
    else:
        ex, owned = chunks_mod.resolve_executor(executor)
        try:
            parts = chunks_mod.plan(ex, directions, chunks)
            items = [(robot, directions, list(range(s.start, s.stop)), steps) for s in parts]
            res = chunks_mod.run(ex, _workspace_chunk, items,
                                 sizes=[(s.stop - s.start) * steps for s in parts], progress=progress,
                                 what="workspace", describe=lambda i: f"rays {parts[i].start}..{parts[i].stop - 1} "
                                                                      f"of {directions}")
        finally:
            if owned:
                ex.close()
        rejected = 0
        for r_tips, r_tilts, r_cmds, r_rejected in res:
            tips += list(r_tips)
            tilts += [float(v) for v in r_tilts]
            cmds += list(r_cmds)
            rejected += int(r_rejected)
    T = np.array(tips)
    return Workspace(name=name, pretension=robot.pretension, tips=T, tilts=np.array(tilts), dL=np.array(cmds),
                     reach=float(np.linalg.norm(T, axis=1).max()), radius=float(np.hypot(T[:, 0], T[:, 1]).max()),
                     angle=float(np.max(tilts)), neutral_tip=neutral.pose.position.copy(), rejected=rejected)


class WorkspaceNode(Node):
    """Sample a stiffness state's reachable set: reach distance, working radius, largest angle from the axis."""

    type_name = "analysis.workspace"
    robot = _ROBOT
    directions = Param(24, type=int, doc="bending directions sampled (rays around the axis)")
    steps = Param(10, type=int, doc="samples along each ray, out to the limits")
    name = Param("", type=str, doc="the state's name (default: the robot's)")
    progress = _PROGRESS
    executor = _EXECUTOR

    workspace = Output(type=dict, doc="the samples and numbers, for plot.workspace")
    tips = Output(type=np.ndarray, unit="m", doc="K x 3 end-effector positions (base frame)")
    reach = Output(type=float, unit="m", doc="largest distance of the end effector from the base centre")
    radius = Output(type=float, unit="m", doc="working radius: largest distance from the primary axis")
    angle = Output(type=float, unit="deg", doc="largest tilt of the end plate from the primary axis")
    table = Output(type=str, doc="a one-state table (join several with core.format or print them)")

    def setup(self) -> None:
        self.solvers = SolverCache()
        self.executors = _Executors()

    def close(self) -> None:
        self.executors.close()

    def compute(self, robot: TendonRobot) -> dict[str, Any]:
        p = self.params
        if p["directions"] < 1 or p["steps"] < 1:
            raise ValueError("params 'directions' and 'steps' must be >= 1")
        solver = self.solvers.get(robot)
        executor = self.executors.get(p["executor"])
        enabled = _progress_enabled(p["progress"])
        with Progress(p["directions"] * p["steps"], self.id or "workspace", enabled=enabled) as bar:
            try:
                ws = sample_workspace(solver, directions=p["directions"], steps=p["steps"], progress=bar,
                                      name=p["name"] or robot.name, executor=executor)
            except chunks_mod.ChunkError as e:
                raise _chunk_failed(e) from None
        return {"workspace": ws.as_dict(), "tips": ws.tips, "reach": ws.reach, "radius": ws.radius, "angle": ws.angle,
                "table": Workspace.HEADER + "\n" + ws.row()}


# The paper's measured range of motion (Hsieh and Hou, "Adaptive Stiffness", section Adaptive Stiffness).
PAPER_RANGE = {"high": {"reach": 0.220, "radius": 0.070, "angle": 38.0},
               "low": {"reach": 0.310, "radius": 0.175, "angle": 74.0}}


class CompareWorkspace(Node):
    """A high- and a low-stiffness workspace side by side, with their ratios (and the paper's, for reference)."""

    type_name = "analysis.compare_workspace"
    high = Input(type=dict, doc="workspace of the high-stiffness state (analysis.workspace)")
    low = Input(type=dict, doc="workspace of the low-stiffness state")
    paper = Param(True, type=bool, doc="add the paper's measured numbers (220/310 mm, 70/175 mm, 38/74 deg)")

    table = Output(type=str, doc="a text table")
    ratios = Output(type=np.ndarray, doc="high / low for reach, working radius and angle")
    workspaces = Output(type=list, doc="[high, low], for plot.workspace")

    def compute(self, high: dict, low: dict) -> dict[str, Any]:
        for port, ws in (("high", high), ("low", low)):
            if not isinstance(ws, dict) or not {"reach", "radius", "angle"} <= set(ws):
                raise ValueError(f"input '{port}': expected the workspace output of analysis.workspace")
        keys = ("reach", "radius", "angle")
        r = np.array([high[k] / low[k] for k in keys])
        rows = [f"{'':<22} {'reach mm':>9} {'radius mm':>10} {'angle deg':>10}"]
        for label, ws in ((high.get("name") or "high stiffness", high), (low.get("name") or "low stiffness", low)):
            rows.append(f"{label:<22} {ws['reach'] * 1e3:>9.1f} {ws['radius'] * 1e3:>10.1f} {ws['angle']:>10.1f}")
        rows.append(f"{'ratio high / low':<22} {r[0]:>9.2f} {r[1]:>10.2f} {r[2]:>10.2f}")
        if self.params["paper"]:
            ph, pl = PAPER_RANGE["high"], PAPER_RANGE["low"]
            rows.append(f"{'paper: high':<22} {ph['reach'] * 1e3:>9.0f} {ph['radius'] * 1e3:>10.0f} {ph['angle']:>10.0f}")
            rows.append(f"{'paper: low':<22} {pl['reach'] * 1e3:>9.0f} {pl['radius'] * 1e3:>10.0f} {pl['angle']:>10.0f}")
            rows.append(f"{'paper: ratio':<22} {ph['reach'] / pl['reach']:>9.2f} {ph['radius'] / pl['radius']:>10.2f} "
                        f"{ph['angle'] / pl['angle']:>10.2f}")
        return {"table": "\n".join(rows), "ratios": r, "workspaces": [high, low]}
