"""The workspace figure: the range of motion of each stiffness state, side by side.

The paper compares a high and a low stiffness state by their reach distance D, working radius R
and reachable angle theta from the primary axis.  The design, in the order
:func:`workspace_figure` runs it:

1. **Read the states** (:func:`as_workspace`): each a dict or an object with ``name``, ``tips``
   ((K, 3) m), ``tilts``, ``base``, ``reach``, ``radius``, ``angle``; missing numbers are derived
   from the tips; errors name the state.
2. **One set of limits for all** (:func:`_shared_limits`): the comparison is the point, so every
   column uses the same x, y and z ranges, in mm.
3. **Lay out the rows** (:func:`_layout`): side view (x-z), top view (x-y) and, when tilts are
   given, a histogram row; each row as tall as its equal-aspect view needs.
4. **Draw each column**: :func:`_draw_side_view` (tips, reach arc and max-angle rays),
   :func:`_draw_top_view` (tips and the working-radius circle), then
   :func:`_draw_tilt_histograms` (one bin set and one count scale for all states).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from .output import brief, new_figure

if TYPE_CHECKING:  # typing only: importing matplotlib costs a few hundred ms
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["workspace_figure", "as_workspace"]

_COLUMN_WIDTH = 4.6   # inches per state


@dataclass
class WorkspaceState:
    """One stiffness state's workspace, checked, in metres and degrees: what a column draws."""

    name: str
    tips: np.ndarray     # (K, 3), finite rows only
    tilts: np.ndarray | None
    base: np.ndarray     # (3,)
    reach: float
    radius: float
    angle: float


def _field(item: Any, key: str, default: Any = None) -> Any:
    if isinstance(item, Mapping):
        return item.get(key, default)
    return getattr(item, key, default)


def as_workspace(item: Any, k: int) -> WorkspaceState:
    """State ``k`` of the ``workspaces`` input, checked; missing numbers derived from its tips."""
    if isinstance(item, WorkspaceState):
        return item
    name = str(_field(item, "name") or f"state {k + 1}")
    where = f"'workspaces' item {k} ({name})"
    tips = _field(item, "tips")
    if tips is None:
        raise ValueError(f"{where}: missing 'tips', the (K, 3) end-effector positions in metres")
    try:
        tips = np.asarray(tips, dtype=float)
        if tips.size == 0:
            tips = tips.reshape(0, 3)
        base = np.asarray(_field(item, "base", (0.0, 0.0, 0.0)), dtype=float).ravel()
        tilts = _field(item, "tilts")
        tilts = None if tilts is None else np.asarray(tilts, dtype=float).ravel()
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None
    if tips.ndim != 2 or tips.shape[1] != 3:
        raise ValueError(f"{where}: 'tips' must have shape (K, 3), got {tips.shape}")
    if base.shape != (3,):
        raise ValueError(f"{where}: 'base' must be 3 coordinates, got shape {base.shape}")
    tips = tips[np.isfinite(tips).all(axis=1)]
    rel = tips - base

    def number(key: str, fallback: float) -> float:
        value = _field(item, key)
        try:
            return fallback if value is None else float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: {key!r} must be a number, got {brief(value)}") from None

    with np.errstate(invalid="ignore"):
        reach = number("reach", float(np.linalg.norm(rel, axis=1).max()) if len(rel) else math.nan)
        radius = number("radius", float(np.hypot(rel[:, 0], rel[:, 1]).max()) if len(rel) else math.nan)
        if tilts is not None and np.isfinite(tilts).any():
            fallback = float(np.nanmax(tilts))
        elif len(rel):
            fallback = float(np.degrees(np.arctan2(np.hypot(rel[:, 0], rel[:, 1]), rel[:, 2])).max())
        else:
            fallback = math.nan
        angle = number("angle", fallback)
    return WorkspaceState(name, tips, tilts, base, reach, radius, angle)


def as_list(value: Any) -> list[Any]:
    """The ``workspaces`` input as a list of states (one state alone is a list of one)."""
    if value is None:
        return []
    if isinstance(value, np.ndarray) and value.dtype == object and value.ndim == 1:
        return list(value)
    if isinstance(value, Mapping) or not isinstance(value, (list, tuple)):
        return [value]
    return list(value)


def _limits(values: list[np.ndarray], pad: float = 0.08) -> tuple[float, float]:
    v = np.concatenate([np.ravel(x) for x in values]) if values else np.zeros(1)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return -1.0, 1.0
    lo, hi = float(v.min()), float(v.max())
    span = hi - lo or max(abs(lo), 1.0)
    return lo - pad * span, hi + pad * span


def _sector(state: WorkspaceState, steps: int = 61) -> np.ndarray:
    """(steps, 2) x-z points (mm) of the reach arc between the max-angle rays, in the side view."""
    if not (math.isfinite(state.reach) and math.isfinite(state.angle)):
        return np.empty((0, 2))
    t = np.radians(np.linspace(-state.angle, state.angle, steps))
    return 1000.0 * np.column_stack([state.base[0] + state.reach * np.sin(t),
                                     state.base[2] + state.reach * np.cos(t)])


def _mm(value: float) -> str:
    return f"{value * 1000.0:.0f} mm" if math.isfinite(value) else "n/a"


def _deg(value: float) -> str:
    return f"{value:.0f}°" if math.isfinite(value) else "n/a"


def workspace_figure(workspaces: Sequence[Any], *, title: str | None = None,
                     histogram: bool | None = None) -> "Figure":
    """The range of motion of each stiffness state, side by side on the same axis limits.

    One column per state.  Top row: side view (x-z) of the end-effector tips with the base, the
    reach D as an arc between the two rays at the max angle theta from the primary axis (z).
    Second row: top view (x-y) with the working-radius circle R around the primary axis.  Third
    row (when tilts are given): histogram of the tilts with theta marked.  Axes are in mm; each
    column's title gives D, R and theta.

    Parameters
    ----------
    workspaces
        One dict (or object with these attributes) per state: ``name``, ``tips`` ((K, 3) metres,
        base frame, z the primary axis), ``tilts`` ((K,) degrees, optional), ``base`` ((3,),
        default the origin), ``reach`` (m), ``radius`` (m), ``angle`` (deg).  A missing ``reach``
        is the largest tip distance from the base, ``radius`` the largest distance from the
        primary axis, ``angle`` the largest tilt (else the largest tip direction from the axis).
    title
        Figure title.
    histogram
        Draw the tilt histograms; default: when any state has tilts.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        No states, or a state without ``tips`` or with a bad shape (the message names it).

    Examples
    --------
    >>> tips = [[0.0, 0.0, 0.3], [0.1, 0.0, 0.28], [0.0, -0.1, 0.28]]
    >>> fig = workspace_figure([{"name": "low stiffness", "tips": tips, "tilts": [0, 30, 30]}])
    >>> len(fig.axes)          # side view, top view, histogram
    3
    """
    states = [as_workspace(item, k) for k, item in enumerate(as_list(workspaces))]
    if not states:
        raise ValueError("'workspaces': no stiffness states to draw")
    if histogram is None:
        histogram = any(st.tilts is not None and st.tilts.size for st in states)
    xlim, ylim, zlim = _shared_limits(states)
    fig, axes = _layout(len(states), xlim, ylim, zlim, histogram)
    for col, st in enumerate(states):
        _draw_side_view(axes[0, col], st, f"C{col}", xlim, zlim)
        _draw_top_view(axes[1, col], st, f"C{col}", xlim, ylim)
    if histogram:
        _draw_tilt_histograms(axes[2], states)
    if title:
        fig.suptitle(title)
    return fig


def _shared_limits(states: Sequence[WorkspaceState]) -> tuple[tuple[float, float], ...]:
    """(xlim, ylim, zlim) in mm that fit every state's tips, base, circle and arc."""
    xs, ys, zs = [], [], []
    for st in states:
        tips, base = st.tips * 1000.0, st.base * 1000.0
        sector = _sector(st)
        r = st.radius * 1000.0 if math.isfinite(st.radius) else 0.0
        xs += [tips[:, 0], base[[0]] - r, base[[0]] + r, sector[:, 0]]
        ys += [tips[:, 1], base[[1]] - r, base[[1]] + r]
        zs += [tips[:, 2], base[[2]], sector[:, 1]]
    return _limits(xs), _limits(ys), _limits(zs)


def _layout(count: int, xlim: tuple[float, float], ylim: tuple[float, float], zlim: tuple[float, float],
            histogram: bool) -> tuple["Figure", np.ndarray]:
    """The figure and its (rows, count) axes: rows as tall as their equal-aspect views need (no white bands)."""
    width = (xlim[1] - xlim[0]) or 1.0
    ratios = [float(np.clip((zlim[1] - zlim[0]) / width, 0.3, 2.0)),
              float(np.clip((ylim[1] - ylim[0]) / width, 0.3, 2.0))] + ([0.6] if histogram else [])
    column = _COLUMN_WIDTH
    fig = new_figure(max(column * count, 5.0), 0.75 * column * sum(ratios) + 0.8 * len(ratios) + 0.6)
    axes = fig.subplots(len(ratios), count, squeeze=False, gridspec_kw={"height_ratios": ratios})
    return fig, axes


def _marker_size(tips: np.ndarray) -> float:
    return float(np.clip(3000.0 / max(len(tips), 1), 4.0, 30.0))


def _draw_side_view(side: "Axes", st: WorkspaceState, colour: str, xlim: tuple[float, float],
                    zlim: tuple[float, float]) -> None:
    """x-z: the tips, the primary axis, the reach arc D between the rays at the max angle theta, the base."""
    tips, base = st.tips * 1000.0, st.base * 1000.0
    side.scatter(tips[:, 0], tips[:, 2], s=_marker_size(tips), color=colour, alpha=0.6, edgecolors="none",
                 label="tips")
    side.axvline(base[0], color="0.5", linestyle="-.", linewidth=0.8)   # the primary axis
    sector = _sector(st)
    if len(sector):
        side.plot(sector[:, 0], sector[:, 1], color="k", linestyle=":", label=f"reach D = {_mm(st.reach)}")
        for end in (sector[0], sector[-1]):
            side.plot([base[0], end[0]], [base[2], end[1]], color="k", linestyle="--", linewidth=1.0)
        side.lines[-1].set_label(f"max angle θ = {_deg(st.angle)}")
    side.plot(base[0], base[2], marker="^", color="k", markersize=8, linestyle="none", label="base")
    side.set(xlim=xlim, ylim=zlim, xlabel="x (mm)", ylabel="z (mm)")
    side.set_aspect("equal", adjustable="box")
    side.set_title(f"{st.name}\nD = {_mm(st.reach)}, R = {_mm(st.radius)}, θ = {_deg(st.angle)}",
                   fontsize="medium")
    side.legend(fontsize="x-small", loc="best")


def _draw_top_view(top: "Axes", st: WorkspaceState, colour: str, xlim: tuple[float, float],
                   ylim: tuple[float, float]) -> None:
    """x-y: the tips, the working-radius circle R around the primary axis, the axis itself."""
    tips, base = st.tips * 1000.0, st.base * 1000.0
    top.scatter(tips[:, 0], tips[:, 1], s=_marker_size(tips), color=colour, alpha=0.6, edgecolors="none",
                label="tips")
    if math.isfinite(st.radius):
        t = np.linspace(0.0, 2.0 * math.pi, 181)
        r = st.radius * 1000.0
        top.plot(base[0] + r * np.cos(t), base[1] + r * np.sin(t), color="k", linestyle="--",
                 label=f"working radius R = {_mm(st.radius)}")
    top.plot(base[0], base[1], marker="+", color="k", markersize=10, linestyle="none", label="primary axis")
    top.set(xlim=xlim, ylim=ylim, xlabel="x (mm)", ylabel="y (mm)")
    top.set_aspect("equal", adjustable="box")
    top.legend(fontsize="x-small", loc="best")


def _draw_tilt_histograms(row: Sequence["Axes"], states: Sequence[WorkspaceState]) -> None:
    """One histogram of tilts per state, on one set of bins and one count scale, theta marked."""
    finite = [st.tilts[np.isfinite(st.tilts)] for st in states if st.tilts is not None]
    every = np.concatenate(finite) if finite else np.zeros(0)
    edges = np.histogram_bin_edges(every, bins=min(40, max(5, int(math.sqrt(every.size)) or 5))) \
        if every.size else np.linspace(0.0, 90.0, 19)
    top_count = 0.0
    for col, (ax, st) in enumerate(zip(row, states)):
        if st.tilts is not None and np.isfinite(st.tilts).any():
            counts, _, _ = ax.hist(st.tilts[np.isfinite(st.tilts)], bins=edges, color=f"C{col}", alpha=0.8)
            top_count = max(top_count, float(np.max(counts)))
        if math.isfinite(st.angle):
            ax.axvline(st.angle, color="k", linestyle="--", linewidth=1.0, label=f"θ = {_deg(st.angle)}")
            ax.legend(fontsize="x-small")
        ax.set(xlabel="tilt from primary axis (deg)", ylabel="samples")
    right = max([float(edges[-1])] + [st.angle * 1.05 for st in states if math.isfinite(st.angle)])
    for ax in row[:len(states)]:
        ax.set_xlim(min(0.0, float(edges[0])), right)
        ax.set_ylim(0.0, max(top_count, 1.0) * 1.08)
