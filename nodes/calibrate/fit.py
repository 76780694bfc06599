"""Least squares with uncertainty: the fit of a log's poses, and the machinery the range-of-motion fit shares.

Design
------
:func:`least_squares_fit` wraps :func:`scipy.optimize.least_squares` (trust region reflective, box
bounds, optionally a robust loss) for residuals of named parameters:

* **scaled units**: each parameter is optimised as ``(value - initial) / scale`` (:class:`FreeParameter`;
  for the model's parameters the scales of :data:`~flowgraph_nodes.calibrate.model.PARAMETERS`: 0.1 mm
  of winder radius, 1 mm of pretension or offset, 10 % of an EA), so that a unit step moves the
  residuals by comparable amounts and the problem is well conditioned, and the trust region starts
  at one unit (scipy's first radius is the norm of the start: from zero, 1) instead of at the
  values' own size, whose first trial steps would bend the robot past any sense;
* **uncertainty** from the Jacobian J at the solution (the analytic one when given, else scipy's
  finite differences): ``cov = s^2 (J^T J)^-1`` with ``s^2 = SS / (m - n)`` the residual variance
  (m residuals, n parameters), standard errors its diagonal's roots, correlations
  ``cov_ij / (se_i se_j)``.  With a robust loss this is the linear formula at the solution, an
  approximation (outliers down-weighted in the fit still count in ``s^2``);
* **identifiability**: the condition number of J^T J with J's columns scaled to unit length
  (independent of units; two parameters correlated by r alone give (1 + r) / (1 - r)); above
  ``condition_limit`` (default 1e4: a pair correlated beyond 0.9998) a warning names the
  parameters of each near-null direction (its eigenvectors' components of at least 0.2): the data
  cannot tell them apart, fix all but one.  (A parameter whose effect is merely small, not collinear
  with the others', is not flagged by it: its standard error, large beside its value, says so);
* **before and after**: the residuals at the initial values and at the solution.

:func:`fit_log` is the log calibration (:mod:`~flowgraph_nodes.calibrate.model`'s forward model
against :mod:`~flowgraph_nodes.calibrate.log`'s rows): residual = measured - model, per row and
measured channel, position in mm times ``position_weight`` and yaw / pitch in degrees times
``angle_weight`` (weights of 1 / instrument sigma make the weighted residual's RMS about 1 at a
good fit and ``s^2`` the noise check); vectorised over rows, with the model's analytic Jacobian.
The derived routing offset of tendon 0 (minus the sum of the others) gets its standard error by
propagation, ``g^T cov g``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .log import CalibrationLog
from .model import POSE_CHANNELS, ForwardModel, parameter

__all__ = ["FreeParameter", "FitResult", "LogFit", "least_squares_fit", "fit_log", "expand_names", "LOSSES"]

LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")


@dataclass(frozen=True)
class FreeParameter:
    """A fitted parameter: initial value, bounds and scale in SI units; ``unit`` and ``factor`` for display."""

    name: str
    initial: float
    lower: float = -math.inf
    upper: float = math.inf
    scale: float = 1.0
    unit: str = ""
    factor: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.initial) and self.scale > 0):
            raise ValueError(f"parameter {self.name}: the initial value must be finite and the scale > 0")
        if not self.lower < self.upper:
            raise ValueError(f"parameter {self.name}: bounds [{self.lower}, {self.upper}] are empty")
        if not self.lower <= self.initial <= self.upper:
            raise ValueError(f"parameter {self.name}: the initial value {self.initial:.6g} is outside its bounds "
                             f"[{self.lower:.6g}, {self.upper:.6g}]")


@dataclass
class FitResult:
    """What a fit found: values and standard errors (SI), covariance, correlation, residuals before and after."""

    parameters: list[FreeParameter]
    values: dict[str, float]
    stderr: dict[str, float]
    covariance: np.ndarray
    correlation: np.ndarray
    residual_before: np.ndarray
    residual_after: np.ndarray
    jacobian: np.ndarray             # d(residual)/d(parameter) at the solution, per SI unit (m x n)
    sigma: float                     # sqrt(SS / (m - n)), NaN without degrees of freedom
    condition: float                 # of the column-scaled J^T J
    unidentifiable: list[list[str]]  # the parameters of each near-null direction
    warnings: list[str]
    success: bool
    message: str
    evaluations: int
    seconds: float
    at_bounds: list[str] = field(default_factory=list)

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]

    @property
    def initial(self) -> dict[str, float]:
        return {p.name: p.initial for p in self.parameters}

    @property
    def rms_before(self) -> float:
        return _rms(self.residual_before)

    @property
    def rms_after(self) -> float:
        return _rms(self.residual_after)


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(r)))) if r.size else math.nan


def _uncertainty(J: np.ndarray, r: np.ndarray, names: Sequence[str], limit: float
                 ) -> tuple[np.ndarray, float, float, list[list[str]]]:
    """(covariance, sigma, condition of the column-scaled J^T J, near-null groups) from J (m x n) and r."""
    m, n = J.shape
    sigma = math.sqrt(float(r @ r) / (m - n)) if m > n else math.nan
    norms = np.linalg.norm(J, axis=0)
    safe = np.where(norms > 0, norms, 1.0)                        # a column of zeros: a parameter with no effect
    _, s, Vt = np.linalg.svd(J / safe, full_matrices=False)
    lam = s ** 2                                                  # eigenvalues of the scaled J^T J, largest first
    cond = float(lam[0] / lam[-1]) if lam[-1] > 0 else math.inf
    groups: list[list[str]] = []
    for k in range(n):
        if lam[k] > 0 and lam[k] * limit >= lam[0]:
            continue                                              # a well-determined direction
        comp = np.abs(Vt[k])
        members = [names[j] for j in np.argsort(-comp) if comp[j] >= 0.2]
        if members and members not in groups:
            groups.append(members)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = (Vt.T / lam) @ Vt                                   # (scaled J^T J)^-1
        cov = (sigma ** 2) * inv / np.outer(safe, safe)
    d = np.diag(cov).copy()
    d[~np.isfinite(d)] = math.inf
    np.fill_diagonal(cov, d)
    return cov, sigma, cond, groups


def _correlation(cov: np.ndarray) -> np.ndarray:
    d = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(divide="ignore", invalid="ignore"):
        c = cov / np.outer(d, d)
    c[~np.isfinite(c)] = math.nan
    np.fill_diagonal(c, 1.0)
    return c


def least_squares_fit(residual: Callable[[dict[str, float]], np.ndarray],
                      parameters: Sequence[FreeParameter], *,
                      jacobian: Callable[[dict[str, float]], np.ndarray] | None = None,
                      loss: str = "linear", f_scale: float = 1.0, max_evaluations: int | None = None,
                      condition_limit: float = 1e4, diff_step: float = 1e-3, tolerance: float = 1e-8) -> FitResult:
    """Minimise ``sum(rho(residual(values)^2))`` over the named parameters, within their bounds.

    ``residual`` maps {name: SI value} to a residual vector; ``jacobian`` (optional) to its (m x n)
    derivative per SI unit of each parameter, in ``parameters``' order.  Without one scipy takes
    forward differences, ``diff_step`` scaled units (near the start; relative further away).  Warnings (bounds
    reached, unidentifiable parameters, no degrees of freedom, no convergence) are in the result.
    """
    from scipy.optimize import least_squares

    if loss not in LOSSES:
        raise ValueError(f"loss must be one of {', '.join(LOSSES)}, got {loss!r}")
    params = list(parameters)
    if not params:
        raise ValueError("nothing to fit: give at least one parameter")
    names = [p.name for p in params]
    scale = np.array([p.scale for p in params])
    x0 = np.array([p.initial for p in params])
    z0 = np.zeros(len(params))                  # the optimiser's variables: (value - initial) / scale
    lo = (np.array([p.lower for p in params]) - x0) / scale
    hi = (np.array([p.upper for p in params]) - x0) / scale

    def values(z: np.ndarray) -> dict[str, float]:
        return {n: float(v) for n, v in zip(names, x0 + z * scale)}

    calls = [0]

    def fun(z: np.ndarray) -> np.ndarray:
        calls[0] += 1
        return np.asarray(residual(values(z)), float)

    started = time.perf_counter()
    r0 = fun(z0)
    if r0.size < len(params):
        raise ValueError(f"{len(params)} parameters but only {r0.size} residuals: give more data or fit fewer")
    kw: dict[str, Any] = dict(bounds=(lo, hi), loss=loss, f_scale=f_scale, method="trf", x_scale=1.0,
                              ftol=tolerance, xtol=tolerance, gtol=tolerance, max_nfev=max_evaluations)
    if jacobian is not None:
        kw["jac"] = lambda z: np.asarray(jacobian(values(z)), float) * scale
    else:
        kw["diff_step"] = diff_step
    sol = least_squares(fun, z0, **kw)
    r1 = np.asarray(sol.fun, float)             # the residuals at the solution (not the loss's)
    if jacobian is not None:
        J = np.asarray(jacobian(values(sol.x)), float)
    else:                                       # scipy's differences at the solution, per SI unit (with a
        J = sol.jac / scale                     # robust loss: scaled by it, as scipy gives them)
    cov, sigma, cond, groups = _uncertainty(J, r1, names, condition_limit)
    se = np.sqrt(np.abs(np.diag(cov)))
    warnings: list[str] = []
    if groups:
        what = "; ".join(" with ".join(g) if len(g) > 1 else f"{g[0]} (it hardly moves the residuals)"
                         for g in groups)
        warnings.append(f"J^T J is ill conditioned (condition number {cond:.3g} with J's columns scaled, limit "
                        f"{condition_limit:.3g}): unidentifiable from these data: {what}; fix all but one of "
                        "each group")
    if not math.isfinite(sigma):
        warnings.append(f"{r1.size} residuals for {len(params)} parameters: no degrees of freedom left, "
                        "the standard errors are unknown")
    at_bounds = [n for n, a in zip(names, sol.active_mask) if a != 0]
    if at_bounds:
        warnings.append("at a bound (the fit wants beyond it; its standard error assumes it free): "
                        + ", ".join(at_bounds))
    if not sol.success:
        warnings.append(f"the fit did not converge: {sol.message}")
    return FitResult(parameters=params, values=values(sol.x), stderr={n: float(v) for n, v in zip(names, se)},
                     covariance=cov, correlation=_correlation(cov), residual_before=r0, residual_after=r1,
                     jacobian=J, sigma=sigma, condition=cond, unidentifiable=groups, warnings=warnings,
                     success=bool(sol.success), message=str(sol.message), evaluations=calls[0],
                     seconds=time.perf_counter() - started, at_bounds=at_bounds)


# ---------------------------------------------------------------------------------------- the log fit
def expand_names(names: Sequence[str], tendons: int) -> list[str]:
    """The fit list with ``offsets`` spread into ``offset1 .. offset{t-1}`` (tendon 0's is derived).

    >>> expand_names(["winder_radius", "offsets", "cable_EA"], 3)
    ['winder_radius', 'offset1', 'offset2', 'cable_EA']
    """
    out: list[str] = []
    for n in names:
        new = [f"offset{i}" for i in range(1, tendons)] if n == "offsets" else [str(n)]
        out += [k for k in new if k not in out]
    return out


def _default_bounds(model: ForwardModel, name: str, initial: float) -> tuple[float, float]:
    lo, hi = model.robot.travel
    if name == "winder_radius":
        return 0.5 * initial, 2.0 * initial
    if name == "pretension":
        return -hi, -lo                                   # the neutral command -p stays within the travel
    if name.startswith("offset"):
        return -0.02, 0.02
    return 0.1 * initial, 10.0 * initial                  # an EA


@dataclass
class LogFit:
    """A calibration to a log: the fit, every parameter's value (fixed ones too) and the poses before and after."""

    model: ForwardModel
    log: CalibrationLog
    result: FitResult
    values: dict[str, float]          # every parameter (SI), offset0 included
    stderr: dict[str, float]          # the fitted ones and offset0 (when the offsets are fitted)
    measured: np.ndarray              # (m, c) mm / deg
    before: np.ndarray                # (m, c) the model at the initial values
    after: np.ndarray                 # (m, c) at the fitted ones
    weights: np.ndarray               # (c,) per mm / per deg

    @property
    def channels(self) -> tuple[str, ...]:
        return self.log.channels

    def rms(self, which: str = "after") -> dict[str, float]:
        """Unweighted RMS of measured - model per kind of channel: ``position`` (mm), ``angle`` (deg)."""
        d = self.measured - (self.after if which == "after" else self.before)
        out = {}
        ch = np.array(self.channels)
        for kind, cols in (("position", ("x", "y", "z")), ("angle", ("yaw", "pitch"))):
            sel = np.isin(ch, cols)
            if sel.any():
                out[kind] = _rms(d[:, sel])
        return out

    def table(self, truth: Mapping[str, float] | None = None) -> str:
        """The fit as text: per parameter initial, fitted, standard error [, truth and error in SE], then the
        residuals before and after, the strongest correlations and the warnings."""
        r = self.result
        t = self.model.robot.tendon_count
        truth = dict(truth or {})
        if "offset0" not in truth and all(f"offset{i}" in truth for i in range(1, t)):
            truth["offset0"] = -sum(float(truth[f"offset{i}"]) for i in range(1, t))
        shown = list(r.names) + (["offset0"] if "offset0" in self.stderr else [])
        head = f"{'parameter':<16} {'unit':<4} {'initial':>10} {'fitted':>10} {'stderr':>9}"
        if truth:
            head += f" {'truth':>10} {'error/se':>8}"
        lines = [f"calibration to {self.log.path} ({self.log.rows} rows of {', '.join(self.channels)}; "
                 f"{r.evaluations} evaluations, {r.seconds:.1f} s)", head]
        init = {**self.values, **r.initial}             # the fixed ones kept their initial values
        init["offset0"] = -sum(init[f"offset{i}"] for i in range(1, t))
        for n in shown:
            p = parameter(n)
            f = p.factor
            label = n + (" *" if n == "offset0" else "")
            row = f"{label:<16} {p.unit:<4} {init[n] * f:>10.4f} {self.values[n] * f:>10.4f} {self.stderr[n] * f:>9.4f}"
            if truth:
                if n in truth:
                    known = float(truth[n])
                    se = self.stderr[n]
                    z = (self.values[n] - known) / se if se > 0 else math.nan
                    row += f" {known * f:>10.4f} {z:>+8.2f}"
                else:
                    row += f" {'':>10} {'':>8}"
            lines.append(row)
        if "offset0" in shown:
            lines.append("  * derived: minus the sum of the other offsets (their mean is the pretension's)")
        b, a = self.rms("before"), self.rms("after")
        lines.append(f"{'residual RMS':<22} {'before':>10} {'after':>10}")
        for kind, unit in (("position", "mm"), ("angle", "deg")):
            if kind in a:
                lines.append(f"  {kind + ' (' + unit + ')':<20} {b[kind]:>10.4f} {a[kind]:>10.4f}")
        lines.append(f"  {'weighted':<20} {r.rms_before:>10.4f} {r.rms_after:>10.4f}   (s = {r.sigma:.4g})")
        corr = r.correlation
        pairs = sorted(((abs(corr[i, j]), i, j) for i in range(len(r.names)) for j in range(i)
                        if math.isfinite(corr[i, j])), reverse=True)[:3]
        if pairs:
            lines.append("strongest correlations: " + ", ".join(f"{r.names[i]}~{r.names[j]} {corr[i, j]:+.3f}"
                                                             for _, i, j in pairs))
        lines += [f"warning: {w}" for w in r.warnings]
        return "\n".join(lines)


def fit_log(model: ForwardModel, log: CalibrationLog, fit: Sequence[str], *,
            initial: Mapping[str, float] | None = None, bounds: Mapping[str, Sequence[float]] | None = None,
            position_weight: float = 1.0, angle_weight: float = 1.0, loss: str = "linear", f_scale: float = 1.0,
            condition_limit: float = 1e4, max_evaluations: int = 60) -> LogFit:
    """Fit the forward model's parameters ``fit`` (names of :func:`~flowgraph_nodes.calibrate.model.parameter_names`,
    or ``offsets`` for all of them) to the log by least squares (module docstring).

    ``initial`` values (SI) override the model's nominal ones (for fixed parameters too); ``bounds``
    ({name: [lower, upper]}, SI) the defaults: winder radius 0.5 to 2 times its initial value,
    pretension within the tendon travel, offsets +-20 mm, an EA 0.1 to 10 times its initial value.
    """
    if log.tendons != model.robot.tendon_count or log.rows != model.rows:
        raise ValueError(f"the log has {log.rows} rows of {log.tendons} tendon commands, the model "
                         f"{model.rows} of {model.robot.tendon_count}")
    if not (position_weight > 0 and angle_weight > 0):
        raise ValueError("the weights must be > 0")
    names = expand_names(fit, model.robot.tendon_count)
    for n in names:
        if n not in model.names:
            raise ValueError(f"cannot fit {n!r}: the parameters are {', '.join(model.names)} (or 'offsets')")
    if log.kind == "dL" and "winder_radius" in names:
        raise ValueError("the log gives tendon lengths (dL0..), not steps: the winder radius cannot be fitted")
    base = model.full({k: v for k, v in (initial or {}).items()})
    params = []
    for n in names:
        lo, hi = (bounds or {}).get(n, _default_bounds(model, n, base[n]))
        p = parameter(n)
        scale = p.scale if p.scale > 0 else 0.1 * abs(base[n])
        params.append(FreeParameter(n, base[n], float(lo), float(hi), scale, p.unit, p.factor))
    measured = log.measured()
    chan = [POSE_CHANNELS.index(c) for c in log.channels]
    to_shown = np.array([1e3, 1e3, 1e3, math.degrees(1), math.degrees(1)])[chan]
    w = np.array([position_weight if c in ("x", "y", "z") else angle_weight for c in log.channels])

    def full(vals: Mapping[str, float]) -> dict[str, float]:
        return {**base, **vals}

    def predicted(vals: Mapping[str, float]) -> np.ndarray:
        return model.poses(full(vals))[:, chan] * to_shown

    def residual(vals: Mapping[str, float]) -> np.ndarray:
        return ((measured - predicted(vals)) * w).reshape(-1)

    def jacobian(vals: Mapping[str, float]) -> np.ndarray:
        J = model.jacobian(full(vals), names)[:, chan, :] * to_shown[None, :, None]
        return -(J * w[None, :, None]).reshape(-1, len(names))

    before = predicted({})
    res = least_squares_fit(residual, params, jacobian=jacobian, loss=loss, f_scale=f_scale,
                            condition_limit=condition_limit, max_evaluations=max_evaluations)
    values = full(res.values)
    after = predicted(values)
    bad = model.unconverged(values)
    if bad:
        where = [int(log.lines[k]) for k in bad[:5]] if log.lines is not None else bad[:5]
        res.warnings.append(f"{len(bad)} rows' equilibria did not converge at the fitted values (log lines "
                            f"{', '.join(map(str, where))}{', ...' if len(bad) > 5 else ''})")
    stderr = dict(res.stderr)
    offs = [n for n in names if n.startswith("offset")]
    t = model.robot.tendon_count
    values["offset0"] = -sum(values[f"offset{i}"] for i in range(1, t))
    if offs:
        g = np.array([-1.0 if n.startswith("offset") else 0.0 for n in names])
        stderr["offset0"] = float(math.sqrt(max(0.0, g @ res.covariance @ g)))
    return LogFit(model=model, log=log, result=res, values=values, stderr=stderr, measured=measured,
                  before=before, after=after, weights=w)
