"""The range-of-motion target: calibrate the parameters that set it to the paper's measured numbers.

Design
------
The paper measures each stiffness state's reach distance D, working radius R and largest angle
from the primary axis theta (:data:`~flowgraph_nodes.robot.analysis.PAPER_RANGE`: low stiffness
310 mm, 175 mm, 74 deg; high 220 mm, 70 mm, 38 deg).  The model's are
:func:`~flowgraph_nodes.robot.analysis.sample_workspace`'s, of a low and a high stiffness robot.
:func:`fit_range` fits, by least squares on the relative errors ``model / paper - 1`` of those six
numbers (:func:`~flowgraph_nodes.calibrate.fit.least_squares_fit`, finite differences), the
parameters of :data:`RANGE_PARAMETERS`:

* ``pretension_low``, ``pretension_high``: each state's pretension (m);
* ``travel``: the winders' travel, shared (m; the robots' travel scaled to this half-width);
* ``tool_offset``: where the measured point sits above the end plate, shared (m);
* ``cable_EA``: the cables' EA, shared (N).

Which of them six numbers identify (measured at the nominal states of graphs/stiffness_states.yaml,
per mm of the parameter or per 10 % of the EA): ``pretension_low`` moves only the low reach (-0.97
mm/mm: the low state's bends end with the pulled tendon at the travel limit, whatever the
pretension, so its radius and angle do not see it); ``pretension_high`` all three high numbers
(-1.0 mm, -5.1 mm, -2.2 deg); ``travel`` both states' radii and angles (+1.5 mm and +0.72 deg low,
+4.8 mm and +2.1 deg high) and not the reaches; ``tool_offset`` both reaches (1:1) and radii (0.7,
0.5).  Four independent handles on six numbers: the default fit, with two degrees of freedom left.
``cable_EA`` is not identifiable: with the tendons' lengths imposed, only the ratio of cable to
tendon stiffness shapes the equilibria and the tendons hardly stretch (10 % of cable EA moves the
six numbers by less than 0.03 mm or deg): fitted, it runs to a bound with a standard error many
times its value.  (Its effect is small rather than collinear with the others', so the column-scaled
condition number of :mod:`~flowgraph_nodes.calibrate.fit` does not flag it; its standard error does.)
The cables' strain limit also bounds a range of motion, but sampled rays stop at a whole step, so
the numbers are step functions of it (no gradient): it is not fitted.

**Cost**: every evaluation samples two workspaces, each from an equilibrium warm-started at the
last evaluation's neutral one (a solver per evaluation; the workspaces are most of the time).
Coarse sampling is enough: the extremes are the ends of the rays that pull one tendon and that pull
the other two, and for a spine of 3-fold symmetry ``directions: 2`` (psi = 0 and 180 degrees) has
one of each; ``steps: 1`` (one solve per ray, from the neutral pose: the solver's predictor carries
it) gives the numbers of 24 directions of 10 steps to 0.001 mm / deg at the nominal and at the
fitted states of the paper's spine, in about 0.05 to 0.3 s per workspace instead of 1 to 5 s.  The
four-parameter fit takes about 35 evaluations: 7 s on an idle 2-core machine (up to 25 s on a
busy one).  A robot without that symmetry needs more directions (6 or more), and a sample whose solve
does not converge is dropped by the sampler: :attr:`RangeFit.warnings` says so (raise ``steps``).
A pretension beyond the travel leaves no bend: that state's numbers are then its neutral pose's.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Mapping, Sequence

import numpy as np

from ..robot.analysis import PAPER_RANGE, Workspace, sample_workspace
from ..robot.equilibrium import RobotSolver, equilibrate
from ..robot.model import TendonRobot
from .fit import FitResult, FreeParameter, least_squares_fit
from .model import cable_EA, with_stiffness

__all__ = ["RANGE_PARAMETERS", "DEFAULT_RANGE_FIT", "RangeModel", "RangeFit", "fit_range", "NUMBERS"]

#: name -> (unit shown, factor per SI unit, scale of the optimiser's unit (0: 10 % of the initial value), doc)
RANGE_PARAMETERS: dict[str, tuple[str, float, float, str]] = {
    "pretension_low": ("mm", 1e3, 1e-3, "the low stiffness state's pretension"),
    "pretension_high": ("mm", 1e3, 1e-3, "the high stiffness state's pretension"),
    "travel": ("mm", 1e3, 1e-3, "half-width of the winders' travel (both states)"),
    "tool_offset": ("mm", 1e3, 1e-3, "measured point above the end plate (both states)"),
    "cable_EA": ("N", 1.0, 0.0, "the cables' EA (both states)"),
}
DEFAULT_RANGE_FIT = ("pretension_low", "pretension_high", "travel", "tool_offset")
#: the numbers a state's range of motion is: (key, label, factor for display)
NUMBERS = (("reach", "reach (mm)", 1e3), ("radius", "radius (mm)", 1e3), ("angle", "angle (deg)", 1.0))
STATES = ("low", "high")


class RangeModel:
    """A low and a high stiffness robot's range-of-motion numbers for trial parameters (warm-started)."""

    def __init__(self, low: TendonRobot, high: TendonRobot, *, directions: int = 2, steps: int = 1):
        for port, r in (("low", low), ("high", high)):
            if not isinstance(r, TendonRobot):
                raise ValueError(f"input '{port}': expected a robot from kinematics.robot, got {type(r).__name__}")
        if directions < 1 or steps < 1:
            raise ValueError("directions and steps must be >= 1")
        self.robots = {"low": low, "high": high}
        self.directions, self.steps = int(directions), int(steps)
        self._travel0 = {k: r.travel for k, r in self.robots.items()}
        self._half0 = {k: 0.5 * (r.travel[1] - r.travel[0]) for k, r in self.robots.items()}
        try:
            ea = cable_EA(low)
        except ValueError:
            ea = math.nan
        self._cable0 = ea
        self.nominal = {"pretension_low": low.pretension, "pretension_high": high.pretension,
                        "travel": self._half0["low"], "tool_offset": low.tool_offset, "cable_EA": ea}
        self._neutral: dict[str, np.ndarray | None] = {k: r.neutral_points for k, r in self.robots.items()}
        self.evaluations = 0

    def full(self, values: Mapping[str, float] | None = None) -> dict[str, float]:
        out = dict(self.nominal)
        for k, v in (values or {}).items():
            if k not in out:
                raise ValueError(f"unknown parameter {k!r} (known: {', '.join(RANGE_PARAMETERS)})")
            out[k] = float(v)
        return out

    def robot(self, state: str, values: Mapping[str, float] | None = None) -> TendonRobot:
        """The state's robot at these values, with its neutral equilibrium (warm-started from the last one)."""
        v = self.full(values)
        base = self.robots[state]
        s = v["travel"] / self._half0[state]
        lo, hi = self._travel0[state]
        r = replace(base, pretension=v[f"pretension_{state}"], travel=(lo * s, hi * s), tool_offset=v["tool_offset"],
                    neutral_points=self._neutral[state])
        if not math.isnan(self._cable0) and v["cable_EA"] != self._cable0:
            r = with_stiffness(r, v["cable_EA"] / self._cable0)
        r = equilibrate(r)
        if r.neutral_points is not None:
            self._neutral[state] = r.neutral_points
        return r

    def workspace(self, state: str, values: Mapping[str, float] | None = None) -> Workspace:
        """The state's sampled workspace at these values (its neutral pose alone when no bend is left)."""
        r = self.robot(state, values)
        solver = RobotSolver(r)
        lo, hi = r.travel
        if not lo < -r.pretension < hi:                    # no travel left to bend with
            st = solver.solve(r.neutral)
            tip = st.pose.position
            return Workspace(name=r.name, pretension=r.pretension, tips=tip[None, :], tilts=np.array([0.0]),
                             dL=r.neutral[None, :], reach=float(np.linalg.norm(tip)), radius=float(np.hypot(*tip[:2])),
                             angle=math.degrees(st.pose.tilt), neutral_tip=tip.copy())
        return sample_workspace(solver, directions=self.directions, steps=self.steps, name=r.name)

    def numbers(self, values: Mapping[str, float] | None = None) -> dict[str, dict[str, float]]:
        """{state: {reach, radius, angle}} (m, m, deg) at these values."""
        self.evaluations += 1
        out = {}
        for state in STATES:
            ws = self.workspace(state, values)
            out[state] = {"reach": ws.reach, "radius": ws.radius, "angle": ws.angle}
        return out


@dataclass
class RangeFit:
    """The range-of-motion fit: the numbers before and after beside the target, the fit, the calibrated robots."""

    model: RangeModel
    result: FitResult
    target: dict[str, dict[str, float]]
    before: dict[str, dict[str, float]]
    after: dict[str, dict[str, float]]
    values: dict[str, float]
    robots: dict[str, TendonRobot] = field(default_factory=dict)
    workspaces: dict[str, Workspace] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)       # the fit's and the final sampling's

    def errors(self, which: str = "after") -> dict[str, dict[str, float]]:
        """Relative error in percent, model vs target, per state and number."""
        got = self.after if which == "after" else self.before
        return {s: {k: 100.0 * (got[s][k] / t - 1.0) for k, t in self.target[s].items()} for s in self.target}

    def table(self) -> str:
        """Per state and number: the paper's value, the model before and after, the errors; then the parameters."""
        r = self.result
        eb, ea = self.errors("before"), self.errors("after")
        what = "the paper" if self.target == {s: dict(v) for s, v in PAPER_RANGE.items()} else "the target"
        n, d, k = len(r.names), self.model.directions, self.model.steps
        lines = [f"range of motion calibrated to {what} ({sum(len(t) for t in self.target.values())} numbers, "
                 f"{n} parameter{'s' * (n != 1)}; {r.evaluations} evaluations, {r.seconds:.1f} s; sampled "
                 f"{d} direction{'s' * (d != 1)} x {k} step{'s' * (k != 1)})",
                 f"{'state':<16} {'number':<12} {'paper':>8} {'before':>8} {'after':>8} {'error %':>8} "
                 f"{'before %':>9}"]
        for state in STATES:
            label = {"low": "low stiffness", "high": "high stiffness"}[state]
            for key, name, f in NUMBERS:
                if key not in self.target.get(state, {}):
                    continue
                lines.append(f"{label:<16} {name:<12} {self.target[state][key] * f:>8.1f} "
                             f"{self.before[state][key] * f:>8.1f} {self.after[state][key] * f:>8.1f} "
                             f"{ea[state][key]:>+8.1f} {eb[state][key]:>+9.1f}")
                label = ""
        lines.append(f"{'parameter':<16} {'unit':<4} {'initial':>9} {'fitted':>9} {'stderr':>9}")
        for p in r.parameters:
            lines.append(f"{p.name:<16} {p.unit:<4} {p.initial * p.factor:>9.3f} {r.values[p.name] * p.factor:>9.3f} "
                         f"{r.stderr[p.name] * p.factor:>9.3f}")
        lines.append(f"RMS relative error: before {100 * r.rms_before:.1f} %, after {100 * r.rms_after:.1f} %"
                     + (" (standard errors from the misfit left: " f"{len(r.residual_after) - len(r.names)} degrees "
                        "of freedom)" if len(r.residual_after) > len(r.names) else ""))
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def _default_bounds(model: RangeModel, name: str, initial: float) -> tuple[float, float]:
    if name.startswith("pretension"):
        return 0.0, 0.3
    if name == "travel":
        return 0.005, 0.3
    if name == "tool_offset":
        return -0.1, 0.1
    return 0.1 * initial, 10.0 * initial


def fit_range(low: TendonRobot, high: TendonRobot, *, fit: Sequence[str] = DEFAULT_RANGE_FIT,
              target: Mapping[str, Mapping[str, float]] | None = None, initial: Mapping[str, float] | None = None,
              bounds: Mapping[str, Sequence[float]] | None = None, directions: int = 2, steps: int = 1,
              condition_limit: float = 1e4, max_evaluations: int = 60, tolerance: float = 1e-6) -> RangeFit:
    """Fit ``fit`` (of :data:`RANGE_PARAMETERS`) so that the two states' numbers match ``target``
    (default: the paper's, :data:`~flowgraph_nodes.robot.analysis.PAPER_RANGE`) in relative terms.

    ``initial`` (SI) overrides the robots' own values (pretensions, travel half-width, tool offset,
    cable EA); ``bounds`` ({name: [lower, upper]}, SI) the defaults (pretensions 0 to 300 mm, travel 5
    to 300 mm, tool offset +-100 mm, cable EA 0.1 to 10 times its initial value).  ``tolerance``: scipy's
    ftol, xtol and gtol (1e-6: the paper gives its numbers to two or three digits).
    """
    model = RangeModel(low, high, directions=directions, steps=steps)
    tgt = {s: dict(v) for s, v in (target or PAPER_RANGE).items()}
    for s, nums in tgt.items():
        if s not in STATES:
            raise ValueError(f"target: states are 'low' and 'high', got {s!r}")
        for k, val in nums.items():
            if k not in dict((n, 0) for n, _, _ in NUMBERS):
                raise ValueError(f"target {s}: numbers are reach, radius and angle, got {k!r}")
            if not val > 0:
                raise ValueError(f"target {s} {k}: must be > 0, got {val}")
    names = list(dict.fromkeys(fit))
    for n in names:
        if n not in RANGE_PARAMETERS:
            raise ValueError(f"cannot fit {n!r}: the range-of-motion parameters are {', '.join(RANGE_PARAMETERS)}")
    base = model.full(initial)
    if "cable_EA" in names and math.isnan(base["cable_EA"]):
        raise ValueError("the robots' goals have no member labelled a cable: cable_EA cannot be fitted")
    params = []
    for n in names:
        unit, factor, scale, _ = RANGE_PARAMETERS[n]
        lo, hi = (bounds or {}).get(n, _default_bounds(model, n, base[n]))
        params.append(FreeParameter(n, base[n], float(lo), float(hi), scale or 0.1 * abs(base[n]), unit, factor))
    keys = [(s, k) for s in STATES if s in tgt for k, _, _ in NUMBERS if k in tgt[s]]
    want = np.array([tgt[s][k] for s, k in keys])
    def residual(vals: Mapping[str, float]) -> np.ndarray:
        got = model.numbers({**base, **vals})
        return np.array([got[s][k] for s, k in keys]) / want - 1.0

    before = model.numbers(base)
    res = least_squares_fit(residual, params, condition_limit=condition_limit, max_evaluations=max_evaluations,
                            tolerance=tolerance)
    values = {**base, **res.values}
    robots = {s: model.robot(s, values) for s in STATES}
    workspaces = {s: model.workspace(s, values) for s in STATES}
    after = {s: {"reach": w.reach, "radius": w.radius, "angle": w.angle} for s, w in workspaces.items()}
    warnings = list(res.warnings)
    for s, r in robots.items():
        name = r.name or f"{s} stiffness"
        robots[s] = replace(r, name=f"{name} (calibrated)")
        workspaces[s].name = robots[s].name
        if workspaces[s].rejected:
            warnings.append(f"the {s} stiffness workspace dropped {workspaces[s].rejected} samples (a cable over "
                            "its strain limit, or a solve that did not converge: try more steps)")
    return RangeFit(model=model, result=res, target=tgt, before=before, after=after, values=values,
                    robots=robots, workspaces=workspaces, warnings=warnings)
