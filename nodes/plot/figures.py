"""Figures of the paper's results: tendon strain by configuration, and range of motion by stiffness state.

``plot.strain`` draws the strain eps = dL / L of tendons (or cable groups) against the spine's
configuration (alpha, beta) = (yaw, pitch) in degrees, as in the paper's "Cable strain by
configurations" figure; ``plot.workspace`` compares the range of motion of a high and a low stiffness
state (reach distance, working radius and reachable angle from the primary axis).  Both write PNG
and SVG files, relative paths being relative to the graph file::

    strain_map:
      type: plot.strain
      params: {path: out/strain, select: ["L*"]}
      in: {alpha: sweep.alpha, beta: sweep.beta, strains: relax.strains, labels: relax.labels}

The plain functions :func:`strain_figure`, :func:`workspace_figure` and :func:`save_figure` do the
work and can be used without a graph.

matplotlib is imported only when a figure is made, and never through ``pyplot``: every figure is a
:class:`matplotlib.figure.Figure` of its own on an Agg canvas, so nodes draw in any thread, with no
screen and no global state.  Files are replaced atomically: a render that fails leaves the previous
image intact.
"""
from __future__ import annotations

import fnmatch
import math
import os
import secrets
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from flowgraph.node import Input, Node, Output, Param

if TYPE_CHECKING:  # typing only: importing matplotlib costs a few hundred ms
    from matplotlib.figure import Figure

__all__ = ["ALPHA_LABEL", "BETA_LABEL", "sample_layout", "regular_grid", "strain_figure",
           "workspace_figure", "save_figure", "Strain", "Workspace"]

ALPHA_LABEL = "yaw alpha (deg)"
BETA_LABEL = "pitch beta (deg)"

_ANGLE_DECIMALS = 6        # angles equal to 1e-6 deg are the same grid line (float noise of linspace)
_PANEL_SIZE = (4.3, 3.5)   # inches per strain panel
_DPI = 120


# ------------------------------------------------------------------------------------------------
# strain by configuration
# ------------------------------------------------------------------------------------------------

def regular_grid(alpha: Any, beta: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The full regular grid the samples form, in any order, or None.

    A grid is every combination of at least 2 alpha values with at least 2 beta values, each
    exactly once (uneven spacing is fine).

    Returns
    -------
    (alphas, betas, index)
        The sorted distinct angles and an int array of shape ``(len(betas), len(alphas))``:
        ``index[j, i]`` is the sample at ``(alphas[i], betas[j])``.

    Examples
    --------
    >>> a, b, index = regular_grid([10, 0, 10, 0], [5, 5, 0, 0])
    >>> a.tolist(), b.tolist(), index.tolist()
    ([0.0, 10.0], [0.0, 5.0], [[3, 2], [1, 0]])
    >>> regular_grid([0, 10, 20], [0, 5, 0]) is None
    True
    """
    a = np.round(np.asarray(alpha, dtype=float).ravel(), _ANGLE_DECIMALS)
    b = np.round(np.asarray(beta, dtype=float).ravel(), _ANGLE_DECIMALS)
    if a.size != b.size or a.size < 4:
        return None
    alphas, ai = np.unique(a, return_inverse=True)
    betas, bi = np.unique(b, return_inverse=True)
    if len(alphas) < 2 or len(betas) < 2 or len(alphas) * len(betas) != a.size:
        return None
    index = np.full((len(betas), len(alphas)), -1, dtype=int)
    index[bi.ravel(), ai.ravel()] = np.arange(a.size)
    if (index < 0).any():   # as many samples as cells, so a hole means a duplicate
        return None
    return alphas, betas, index


def sample_layout(alpha: Any, beta: Any) -> str:
    """How samples of (alpha, beta) are drawn: ``'grid'``, ``'alpha'``, ``'beta'`` or ``'scatter'``.

    ``'alpha'`` (``'beta'``): only that angle varies, so strain is a line plot against it.

    Examples
    --------
    >>> sample_layout([0, 10, 0, 10], [0, 0, 5, 5])
    'grid'
    >>> sample_layout([0, 10, 20], [5, 5, 5]), sample_layout([0, 0], [1, 2])
    ('alpha', 'beta')
    >>> sample_layout([0, 10, 20], [0, 5, 0])
    'scatter'
    """
    if regular_grid(alpha, beta) is not None:
        return "grid"
    a = np.round(np.asarray(alpha, dtype=float).ravel(), _ANGLE_DECIMALS)
    b = np.round(np.asarray(beta, dtype=float).ravel(), _ANGLE_DECIMALS)
    a_varies = a.size > 1 and np.ptp(a) > 0
    b_varies = b.size > 1 and np.ptp(b) > 0
    if a_varies and not b_varies:
        return "alpha"
    if b_varies and not a_varies:
        return "beta"
    return "scatter"


def _angles(value: Any, port: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"input {port!r}: expected a list of angles in degrees, got {_brief(value)}") from None
    if arr.ndim > 1 and arr.size == max(arr.shape):
        arr = arr.ravel()   # a row or column vector
    if arr.ndim > 1:
        raise ValueError(f"input {port!r}: expected a list of angles in degrees, got an array of shape {arr.shape}")
    arr = np.atleast_1d(arr)
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ValueError(f"input {port!r}: angle {arr[bad[0]]} at sample {bad[0]} is not finite")
    return arr


def _label_names(labels: Any, count: int) -> list[str]:
    if labels is None:
        return [f"strain {k + 1}" for k in range(count)]
    if isinstance(labels, str):
        labels = [labels]
    return [str(x) for x in labels]


def _strain_table(alpha: Any, beta: Any, strains: Any, labels: Any
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Checked (alpha (K,), beta (K,), strains (K, C), labels (C,)); errors name the port."""
    a, b = _angles(alpha, "alpha"), _angles(beta, "beta")
    if a.size != b.size:
        raise ValueError(f"input 'beta': {b.size} angles, but 'alpha' has {a.size}; they must have one per sample")
    try:
        s = np.asarray(strains, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"input 'strains': expected a K x C array of numbers, got {_brief(strains)}") from None
    n_labels = None if labels is None else len(_label_names(labels, 0))
    if s.ndim == 1:
        # one column of K samples, or one sample of C columns
        if s.size == a.size and n_labels in (None, 1):
            s = s[:, None]
        elif a.size == 1:
            s = s[None, :]
    if s.ndim != 2:
        raise ValueError(f"input 'strains': expected shape (K, C) = ({a.size}, C), got {s.shape}")
    if s.shape[0] != a.size:
        raise ValueError(f"input 'strains': shape {s.shape} has {s.shape[0]} rows, but 'alpha' and 'beta' "
                         f"have {a.size} samples (expected shape ({a.size}, C))")
    names = _label_names(labels, s.shape[1])
    if len(names) != s.shape[1]:
        raise ValueError(f"input 'labels': {len(names)} labels for {s.shape[1]} strain columns "
                         f"(strains has shape {s.shape})")
    return a, b, s, names


def _select_columns(labels: list[str], select: Any) -> list[int]:
    """Column indices chosen by labels or fnmatch patterns, in the order of ``select``."""
    if select is None:
        return list(range(len(labels)))
    patterns = [select] if isinstance(select, str) else [str(p) for p in select]
    chosen: list[int] = []
    for pattern in patterns:
        for k, name in enumerate(labels):
            if k not in chosen and (name == pattern or fnmatch.fnmatchcase(name, pattern)):
                chosen.append(k)
    if not chosen:
        raise ValueError(f"input 'select': {patterns} matches none of the labels; "
                         f"available: {', '.join(labels) or '(none)'}")
    return chosen


def _brief(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _new_figure(width: float, height: float) -> "Figure":
    # A Figure of its own on an Agg canvas: pyplot's global figure manager is never involved.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _colour_scale(values: np.ndarray) -> tuple[str, float, float]:
    """(colormap, vmin, vmax): diverging and centred on zero when the values change sign."""
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return "RdBu_r", -1.0, 1.0
    lo, hi = float(finite.min()), float(finite.max())
    if lo < 0.0 < hi:
        m = max(-lo, hi)
        return "RdBu_r", -m, m
    if lo == hi:
        pad = abs(lo) * 0.05 or 1e-12
        lo, hi = lo - pad, hi + pad
    return "viridis", lo, hi


def strain_figure(alpha: Any, beta: Any, strains: Any, labels: Sequence[str] | None, *,
                  title: str | None = None, units: str = "%", shared: bool = False,
                  current: bool = False) -> "Figure":
    """A figure of strain against configuration (alpha, beta) = (yaw, pitch) in degrees.

    * Samples on a full regular grid (in any order): one panel per column, a colour map of strain
      over (alpha, beta) with its colour bar and the zero-strain contour in black.
    * Only one of alpha and beta varies: one panel with a line per column against that angle.
    * Otherwise (a path, scattered samples): one panel per column, the samples coloured by strain.

    Panels are laid out in one row up to 3, then square-ish (2x2, 2x3, 3x3, 3x4, ...).  NaN
    strains are gaps (hollow grey markers in scatter panels).

    Parameters
    ----------
    alpha, beta
        (K,) yaw and pitch of each sample, degrees.
    strains
        (K, C) strain eps = dL / L of each of C tendons or cable groups.
    labels
        (C,) column names; None gives ``strain 1``, ``strain 2``, ...
    title
        Figure title.
    units
        ``'%'`` draws strain in percent, ``''`` as a plain ratio.
    shared
        One colour scale (and one colour bar) for all panels, to compare tendons; else one each.
    current
        Mark the last sample (in live plots: the configuration now).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        Shapes that do not match (the message names the argument), or unknown ``units``.

    Examples
    --------
    >>> grid = [(a, b) for a in (-10, 0, 10) for b in (-5, 5)]
    >>> alpha, beta = zip(*grid)
    >>> fig = strain_figure(alpha, beta, [[a * 1e-3, -a * 1e-3] for a, b in grid], ["L1", "L2"])
    >>> len(fig.axes)          # two maps and their colour bars
    4
    """
    if units not in ("%", ""):
        raise ValueError(f"units must be '%' or '', got {units!r}")
    a, b, s, names = _strain_table(alpha, beta, strains, labels)
    s = s * 100.0 if units == "%" else s
    quantity = "strain (%)" if units == "%" else "strain"
    layout = sample_layout(a, b)
    if layout in ("alpha", "beta"):
        fig = _strain_lines(a, b, s, names, layout, quantity, current)
    else:
        fig = _strain_panels(a, b, s, names, layout, quantity, shared, current)
    if title:
        fig.suptitle(title)
    return fig


def _strain_lines(a: np.ndarray, b: np.ndarray, s: np.ndarray, names: list[str], layout: str,
                  quantity: str, current: bool) -> "Figure":
    fig = _new_figure(7.0, 4.2)
    ax = fig.add_subplot()
    x, fixed = (a, b) if layout == "alpha" else (b, a)
    order = np.argsort(x, kind="stable")   # a function of the angle, whatever the sample order
    marker = "o" if len(x) <= 60 else None
    for k, name in enumerate(names):
        ax.plot(x[order], s[order, k], marker=marker, markersize=3, label=name)
    ax.axhline(0.0, color="0.3", linewidth=0.8, zorder=0)
    if current:
        ax.axvline(x[-1], color="k", linestyle=":", linewidth=1.0, label="now")
    ax.set_xlabel(ALPHA_LABEL if layout == "alpha" else BETA_LABEL)
    ax.set_ylabel(quantity)
    other = "pitch beta" if layout == "alpha" else "yaw alpha"
    ax.set_title(f"{other} = {fixed[0]:g} deg", fontsize="medium")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small", ncols=1 if len(names) <= 5 else 2)
    return fig


def _panel_grid(count: int) -> tuple[int, int]:
    """(rows, columns) of panels: one row up to 3 (the tendons), then square-ish: 2x2, 2x3, 3x3, ..."""
    ncols = max(1, count if count <= 3 else math.ceil(math.sqrt(count)))
    return max(1, math.ceil(count / ncols)), ncols


def _strain_panels(a: np.ndarray, b: np.ndarray, s: np.ndarray, names: list[str], layout: str,
                   quantity: str, shared: bool, current: bool) -> "Figure":
    nrows, ncols = _panel_grid(len(names))
    fig = _new_figure(_PANEL_SIZE[0] * ncols, _PANEL_SIZE[1] * nrows)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax in axes[len(names):]:
        ax.remove()
    axes = axes[:len(names)]
    grid = regular_grid(a, b) if layout == "grid" else None
    scale = _colour_scale(s) if shared else None
    mappable = None
    for k, (ax, name) in enumerate(zip(axes, names)):
        cmap, vmin, vmax = scale or _colour_scale(s[:, k])
        if grid is not None:
            alphas, betas, index = grid
            z = np.ma.masked_invalid(s[index, k])
            mappable = ax.pcolormesh(alphas, betas, z, shading="nearest", cmap=cmap, vmin=vmin, vmax=vmax)
            zero = None
            finite = z.compressed()
            if finite.size and finite.min() < 0.0 < finite.max():
                zero = ax.contour(alphas, betas, z, levels=[0.0], colors="k", linewidths=1.2)
        else:
            ok = np.isfinite(s[:, k])
            size = float(np.clip(4000.0 / max(len(a), 1), 6.0, 40.0))
            mappable = ax.scatter(a[ok], b[ok], c=s[ok, k], s=size, cmap=cmap, vmin=vmin, vmax=vmax,
                                  edgecolors="none")
            if not ok.all():
                ax.scatter(a[~ok], b[~ok], s=size, facecolors="none", edgecolors="0.6", linewidths=0.6)
            zero = None
        if current and len(a):
            ax.plot(a[-1], b[-1], marker="o", markersize=9, markerfacecolor="none", markeredgecolor="k")
        ax.set_title(name)
        ax.set_xlabel(ALPHA_LABEL)
        ax.set_ylabel(BETA_LABEL)
        if not shared:
            bar = fig.colorbar(mappable, ax=ax, label=quantity)
            if zero is not None:
                bar.add_lines(zero)   # the zero contour's place on the colour bar
    if shared and mappable is not None:
        fig.colorbar(mappable, ax=list(axes), label=quantity)
    return fig


# ------------------------------------------------------------------------------------------------
# range of motion by stiffness state
# ------------------------------------------------------------------------------------------------

@dataclass
class _State:
    """One stiffness state's workspace, checked, in metres and degrees."""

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


def _workspace(item: Any, k: int) -> _State:
    if isinstance(item, _State):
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
            raise ValueError(f"{where}: {key!r} must be a number, got {_brief(value)}") from None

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
    return _State(name, tips, tilts, base, reach, radius, angle)


def _as_list(value: Any) -> list[Any]:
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


def _sector(state: _State, steps: int = 61) -> np.ndarray:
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
    states = [_workspace(item, k) for k, item in enumerate(_as_list(workspaces))]
    if not states:
        raise ValueError("'workspaces': no stiffness states to draw")
    if histogram is None:
        histogram = any(st.tilts is not None and st.tilts.size for st in states)
    # one set of limits for every state: the comparison is the point of the figure
    xs, ys, zs = [], [], []
    for st in states:
        tips, base = st.tips * 1000.0, st.base * 1000.0
        sector = _sector(st)
        r = st.radius * 1000.0 if math.isfinite(st.radius) else 0.0
        xs += [tips[:, 0], base[[0]] - r, base[[0]] + r, sector[:, 0]]
        ys += [tips[:, 1], base[[1]] - r, base[[1]] + r]
        zs += [tips[:, 2], base[[2]], sector[:, 1]]
    xlim, ylim, zlim = _limits(xs), _limits(ys), _limits(zs)

    # rows as tall as their equal-aspect views need, so no band of white between them
    width = (xlim[1] - xlim[0]) or 1.0
    ratios = [float(np.clip((zlim[1] - zlim[0]) / width, 0.3, 2.0)),
              float(np.clip((ylim[1] - ylim[0]) / width, 0.3, 2.0))] + ([0.6] if histogram else [])
    column = 4.6
    fig = _new_figure(max(column * len(states), 5.0), 0.75 * column * sum(ratios) + 0.8 * len(ratios) + 0.6)
    axes = fig.subplots(len(ratios), len(states), squeeze=False, gridspec_kw={"height_ratios": ratios})

    for col, st in enumerate(states):
        colour = f"C{col}"
        tips, base = st.tips * 1000.0, st.base * 1000.0
        size = float(np.clip(3000.0 / max(len(tips), 1), 4.0, 30.0))

        side = axes[0, col]
        side.scatter(tips[:, 0], tips[:, 2], s=size, color=colour, alpha=0.6, edgecolors="none", label="tips")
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

        top = axes[1, col]
        top.scatter(tips[:, 0], tips[:, 1], s=size, color=colour, alpha=0.6, edgecolors="none", label="tips")
        if math.isfinite(st.radius):
            t = np.linspace(0.0, 2.0 * math.pi, 181)
            r = st.radius * 1000.0
            top.plot(base[0] + r * np.cos(t), base[1] + r * np.sin(t), color="k", linestyle="--",
                     label=f"working radius R = {_mm(st.radius)}")
        top.plot(base[0], base[1], marker="+", color="k", markersize=10, linestyle="none", label="primary axis")
        top.set(xlim=xlim, ylim=ylim, xlabel="x (mm)", ylabel="y (mm)")
        top.set_aspect("equal", adjustable="box")
        top.legend(fontsize="x-small", loc="best")

    if histogram:
        finite = [st.tilts[np.isfinite(st.tilts)] for st in states if st.tilts is not None]
        every = np.concatenate(finite) if finite else np.zeros(0)
        edges = np.histogram_bin_edges(every, bins=min(40, max(5, int(math.sqrt(every.size)) or 5))) \
            if every.size else np.linspace(0.0, 90.0, 19)
        top_count = 0.0
        for col, st in enumerate(states):
            ax = axes[2, col]
            if st.tilts is not None and np.isfinite(st.tilts).any():
                counts, _, _ = ax.hist(st.tilts[np.isfinite(st.tilts)], bins=edges, color=f"C{col}", alpha=0.8)
                top_count = max(top_count, float(np.max(counts)))
            if math.isfinite(st.angle):
                ax.axvline(st.angle, color="k", linestyle="--", linewidth=1.0, label=f"θ = {_deg(st.angle)}")
                ax.legend(fontsize="x-small")
            ax.set(xlabel="tilt from primary axis (deg)", ylabel="samples")
        right = max([float(edges[-1])] + [st.angle * 1.05 for st in states if math.isfinite(st.angle)])
        for col in range(len(states)):
            axes[2, col].set_xlim(min(0.0, float(edges[0])), right)
            axes[2, col].set_ylim(0.0, max(top_count, 1.0) * 1.08)
    if title:
        fig.suptitle(title)
    return fig


# ------------------------------------------------------------------------------------------------
# files
# ------------------------------------------------------------------------------------------------

def _supported_formats() -> dict[str, str]:
    from matplotlib.backend_bases import FigureCanvasBase

    return FigureCanvasBase.get_supported_filetypes()


def _check_formats(formats: Sequence[str] | str) -> list[str]:
    wanted = [formats] if isinstance(formats, str) else list(formats)
    out = [str(f).lower().lstrip(".") for f in wanted]
    if not out:
        raise ValueError("formats: give at least one image format, e.g. ['png', 'svg']")
    known = _supported_formats()
    unknown = [f for f in out if f not in known]
    if unknown:
        raise ValueError(f"formats: unknown image format {unknown[0]!r} (supported: {', '.join(sorted(known))})")
    return list(dict.fromkeys(out))


def _stem(path: str) -> str:
    """The path without a format suffix: 'out/strain.png' -> 'out/strain'; 'run.1' stays."""
    stem, suffix = os.path.splitext(path)
    return stem if suffix.lower().lstrip(".") in _supported_formats() else path


def save_figure(fig: "Figure", path: str | os.PathLike[str], formats: Sequence[str] = ("png",)) -> list[str]:
    """Write a figure once per format, atomically; return the absolute paths written.

    ``path`` may carry a format suffix or not: ``out/strain`` and ``out/strain.png`` both give
    ``out/strain.png`` and ``out/strain.svg`` for ``formats=('png', 'svg')``.  Folders are created.
    Each file is rendered into a temporary file in the same folder and then renamed over the old
    one, so a render that fails leaves the previous image as it was (and no temporary file).

    Raises
    ------
    ValueError
        An unknown format (the message lists the supported ones).

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     fig = strain_figure([0, 10, 20], [0, 0, 0], [[0.0], [0.01], [0.02]], ["L1"])
    ...     [os.path.basename(p) for p in save_figure(fig, os.path.join(folder, "s.png"), ["png", "svg"])]
    ['s.png', 's.svg']
    """
    fmts = _check_formats(formats)
    stem = _stem(os.path.abspath(os.path.expanduser(os.fspath(path))))
    folder = os.path.dirname(stem)
    os.makedirs(folder, exist_ok=True)
    written = []
    for fmt in fmts:
        target = f"{stem}.{fmt}"
        # a hidden name in the same folder: os.replace is then an atomic rename
        tmp = os.path.join(folder, f".{os.path.basename(target)}.{secrets.token_hex(4)}.tmp")
        fh = open(tmp, "xb")   # default permissions (umask), unlike mkstemp's 0600
        try:
            with fh:
                fig.savefig(fh, format=fmt, dpi=_DPI)
            os.replace(tmp, target)
        except BaseException:
            try:
                os.remove(tmp)
            except OSError:
                pass
            raise
        written.append(target)
    return written


# ------------------------------------------------------------------------------------------------
# nodes
# ------------------------------------------------------------------------------------------------

_clock = time.monotonic   # module attribute, so tests can drive the live mode's min_interval


def _resolve(base_dir: str, path: str) -> str:
    return os.path.abspath(os.path.join(base_dir, os.path.expanduser(path)))


def _planned(target: str, formats: list[str]) -> list[str]:
    """The files save_figure will write (the node's output before its first write)."""
    return [f"{_stem(target)}.{f}" for f in formats]


class Strain(Node):
    """Plot tendon strain eps = dL / L against configuration (alpha, beta); write PNG and SVG.

    Without ``live``, the inputs are a whole sweep (K samples) and the figure is rewritten whenever
    they change: colour maps over (alpha, beta) for a full grid, lines when only one angle varies,
    coloured samples otherwise (see :func:`strain_figure`).  With ``live``, each compute is one
    configuration (alpha, beta numbers, strains a C-vector); the last ``history`` samples are kept
    and the image is rewritten at most once per ``min_interval`` seconds (always on the first
    sample; a rewrite held back is done on a later tick, or at close).  NaN strains are gaps.
    """

    type_name = "plot.strain"
    path = Param(type=str, doc="image file without or with suffix (relative to the graph file)")
    formats = Param(["png", "svg"], type=list[str], doc="image formats, one file each")
    title = Param("", type=str, doc="figure title")
    units = Param("%", type=str, choices=("%", ""), doc="'%': strain in percent; '': as a ratio")
    shared = Param(False, type=bool, doc="one colour scale for all panels")
    live = Param(False, type=bool, doc="one configuration per compute, kept in a rolling history")
    history = Param(2000, type=int, doc="live mode: samples kept")
    min_interval = Param(0.0, type=float, unit="s", doc="live mode: at most one rewrite per this many seconds")
    background = Param(False, type=bool,
                       doc="live mode: render in a worker thread so a slow figure never holds up a tick "
                           "(the newest history is drawn; a failed write is reported at the next compute)")
    alpha = Input(access="list", unit="deg", doc="yaw of each sample (live: of this sample)")
    beta = Input(access="list", unit="deg", doc="pitch of each sample (live: of this sample)")
    strains = Input(access="list", doc="K x C strains, eps = dL / L (live: C values)")
    labels = Input(None, access="list", doc="C column names, e.g. [L1, L2, L3]")
    select = Input(None, access="list", doc="labels or fnmatch patterns to plot (default all), e.g. ['L*']")
    files = Output(type=list[str], doc="absolute paths of the images")
    samples = Output(type=int, doc="samples in the figure")

    def setup(self) -> None:
        p = self.params
        if p["units"] not in ("%", ""):
            raise ValueError(f"param 'units': expected '%' or '', got {p['units']!r}")
        if p["history"] < 1:
            raise ValueError(f"param 'history': expected at least 1 sample, got {p['history']}")
        if not p["min_interval"] >= 0.0:
            raise ValueError(f"param 'min_interval': expected >= 0 s, got {p['min_interval']}")
        self._formats = _check_formats(p["formats"])
        self._target = _resolve(self.base_dir, p["path"])
        self._files = _planned(self._target, self._formats)
        self._history: deque[tuple[float, float, np.ndarray]] = deque(maxlen=p["history"])
        self._labels: list[str] = []
        self._selected: Any = None
        self._pending = False
        self._last_write: float | None = None
        self.writes = 0
        # background rendering: one slot holding the newest job, one worker thread
        self._job: tuple | None = None
        self._job_lock = threading.Lock()
        self._wake = threading.Event()
        self._worker: threading.Thread | None = None
        self._stopping = False
        self._failure: BaseException | None = None

    def compute(self, alpha: Any, beta: Any, strains: Any, labels: Any, select: Any) -> dict[str, Any]:
        if not self.params["live"]:
            a, b, s, names = _strain_table(alpha, beta, strains, labels)
            if a.size == 0:
                raise ValueError("input 'alpha': no samples to plot")
            cols = _select_columns(names, select)
            self._render(a, b, s[:, cols], [names[k] for k in cols], current=False)
            return {"files": self._files, "samples": int(a.size)}
        failure, self._failure = self._failure, None
        if failure is not None:
            raise RuntimeError(f"writing {self._target} in the background failed: {failure}") from failure
        self._append(alpha, beta, strains, labels)
        _select_columns(self._labels, select)   # fail now, naming the port, rather than at the next write
        self._selected = select
        self._pending = True
        if self._last_write is None or _clock() - self._last_write >= self.params["min_interval"]:
            self._flush()
        return {"files": self._files, "samples": len(self._history)}

    def tick(self, dt: float) -> bool:
        # Live mode: once a rewrite held back by min_interval is due, expire the node so that
        # compute writes it in this tick's solve, after any new sample has arrived (an unchanged
        # input adds no sample).  Otherwise the node runs only when its inputs change.
        return bool(self.params["live"] and self._pending and self._last_write is not None
                    and _clock() - self._last_write >= self.params["min_interval"])

    def close(self) -> None:
        if getattr(self, "_pending", False) and self._history:   # setup may have failed
            self._flush()
        worker = getattr(self, "_worker", None)
        if worker is not None:
            self._stopping = True
            self._wake.set()
            worker.join()                      # the last figure is on disk when the graph stops
            self._worker = None
            if self._failure is not None:
                failure, self._failure = self._failure, None
                raise RuntimeError(f"writing {self._target} in the background failed: {failure}") from failure

    # -- live mode ----------------------------------------------------------------------------
    def _append(self, alpha: Any, beta: Any, strains: Any, labels: Any) -> None:
        a, b = _angles(alpha, "alpha"), _angles(beta, "beta")
        for port, v in (("alpha", a), ("beta", b)):
            if v.size != 1:
                raise ValueError(f"input {port!r}: live mode takes one configuration per compute "
                                 f"(a number), got {v.size} values")
        try:
            s = np.asarray(strains, dtype=float).ravel()
        except (TypeError, ValueError):
            raise ValueError(f"input 'strains': expected C numbers, got {_brief(strains)}") from None
        names = _label_names(labels, s.size)
        if len(names) != s.size:
            raise ValueError(f"input 'labels': {len(names)} labels for {s.size} strain values")
        if self._history and (names != self._labels or s.size != self._history[-1][2].size):
            self.warn(f"columns changed from {self._labels} to {names}: history restarted")
            self._history.clear()
        self._labels = names
        sample = (float(a[0]), float(b[0]), s)
        last = self._history[-1] if self._history else None
        # inputs unchanged (only labels or select changed, or a retry after a failed write): no new sample
        if last is None or last[:2] != sample[:2] or not np.array_equal(last[2], s, equal_nan=True):
            self._history.append(sample)

    def _flush(self) -> None:
        a = np.array([x[0] for x in self._history])
        b = np.array([x[1] for x in self._history])
        s = np.array([x[2] for x in self._history])
        cols = _select_columns(self._labels, self._selected)
        job = (a, b, s[:, cols], [self._labels[k] for k in cols])
        if self.params["background"]:
            with self._job_lock:
                self._job = job                # a newer history replaces one not drawn yet
            if self._worker is None:
                self._worker = threading.Thread(target=self._draw_jobs, name=f"plot.strain {self.id}", daemon=True)
                self._worker.start()
            self._wake.set()
        else:
            self._render(*job, current=True)
        self._pending = False
        self._last_write = _clock()

    def _draw_jobs(self) -> None:
        while True:
            self._wake.wait()
            self._wake.clear()
            with self._job_lock:
                job, self._job = self._job, None
            if job is not None:
                try:
                    self._render(*job, current=True)
                except Exception as exc:       # reported on the node at its next compute (or close)
                    self._failure = exc
            if self._stopping:
                with self._job_lock:
                    if self._job is None:
                        return
                self._wake.set()

    def _render(self, a: np.ndarray, b: np.ndarray, s: np.ndarray, names: list[str], *, current: bool) -> None:
        fig = strain_figure(a, b, s, names, title=self.params["title"] or None, units=self.params["units"],
                            shared=self.params["shared"], current=current)
        self._files = save_figure(fig, self._target, self._formats)
        self.writes += 1


class Workspace(Node):
    """Plot the range of motion of each stiffness state side by side; write PNG and SVG.

    ``workspaces`` is a list with one dict (or object with these attributes) per state: ``name``,
    ``tips`` ((K, 3) end-effector positions in metres, z the primary axis), ``tilts`` ((K,) deg),
    ``base``, ``reach`` (m), ``radius`` (m), ``angle`` (deg); see :func:`workspace_figure`.
    """

    type_name = "plot.workspace"
    path = Param(type=str, doc="image file without or with suffix (relative to the graph file)")
    formats = Param(["png", "svg"], type=list[str], doc="image formats, one file each")
    title = Param("", type=str, doc="figure title")
    workspaces = Input(access="list", doc="one workspace per stiffness state (dicts or objects)")
    files = Output(type=list[str], doc="absolute paths of the images")

    def setup(self) -> None:
        self._formats = _check_formats(self.params["formats"])
        self._target = _resolve(self.base_dir, self.params["path"])

    def compute(self, workspaces: Any) -> list[str]:
        try:
            states = [_workspace(item, k) for k, item in enumerate(_as_list(workspaces))]
        except ValueError as exc:
            raise ValueError(f"input {exc}") from None   # the messages start with 'workspaces'
        fig = workspace_figure(states, title=self.params["title"] or None)
        return save_figure(fig, self._target, self._formats)
