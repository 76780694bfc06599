"""The spatial-exploration figure (the paper's "Spatial exploration with adaptive stiffness").

Left, a 3D view of the occupancy map: the occupied voxels' centres coloured by height (the same
colours as the PLY and GLB, :func:`.cloud.height_colours`), the robot's base as a disc at z = 0
and the end effector's path over the time series.  Right, one heat map of the configuration map
per stiffness state: yaw alpha on x, pitch beta on y, each bin grey (unexplored), green
(reachable) or red (blocked by contact), titled with its counts.

The figure is a :func:`flowgraph_nodes.plot.output.new_figure` (its own Agg canvas, no pyplot),
saved with :func:`flowgraph_nodes.plot.output.save_figure`.  The 3D view shows the extent of what
was seen (voxels, path and base, plus a margin) within the grid's bounds, with equal scales.

>>> from .configmap import ConfigurationMap
>>> m = ConfigurationMap((-20, 20), (-20, 20), 10)
>>> _ = m.add("high", [0, 15], [0, 15], [False, True])
>>> fig = exploration_figure([[0.0, 0.0, 0.4], [0.01, 0.0, 0.4]], voxel=0.01,
...                          bounds=[[-0.5, -0.5, 0], [0.5, 0.5, 1]], configurations=m)
>>> [ax.get_title() for ax in fig.axes if ax.name != "3d" and ax.get_label() != "<colorbar>"]
['stiffness high\\n1 reachable, 1 blocked, 14 unexplored']
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from .cloud import height_range
from .configmap import BLOCKED, REACHABLE, UNEXPLORED, ConfigurationMap

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["exploration_figure", "STATE_COLOURS"]

#: heat map colours of UNEXPLORED, REACHABLE, BLOCKED
STATE_COLOURS = ("#c8c8c8", "#3a9d4a", "#d23c32")

#: the 3D view draws at most this many voxels (an even subsample beyond)
MAX_POINTS = 30_000


def exploration_figure(occupied: Any, *, voxel: float, bounds: Sequence[Sequence[float]],
                       configurations: ConfigurationMap | None = None, path: Any = None,
                       base_radius: float = 0.06, title: str | None = None) -> "Figure":
    """The figure (module docstring): occupied centres (K, 3) m, the grid's voxel and bounds, the map, the path (T, 3)."""
    from matplotlib.colors import BoundaryNorm, ListedColormap, Normalize
    from matplotlib.patches import Patch
    from matplotlib.ticker import MaxNLocator

    from ..plot.output import new_figure
    from ..plot.strain import ALPHA_LABEL, BETA_LABEL

    pts = np.asarray(occupied, dtype=float).reshape(-1, 3)
    lo, hi = (np.asarray(b, dtype=float) for b in bounds)
    trace = np.zeros((0, 3)) if path is None else np.asarray(path, dtype=float).reshape(-1, 3)
    trace = trace[np.isfinite(trace).all(1)]
    labels = configurations.labels if configurations is not None else []
    n_maps = max(len(labels), 1)
    cols = min(n_maps, 3)
    rows = math.ceil(n_maps / cols)
    fig = new_figure(6.6 + 3.5 * cols, max(5.4, 3.4 * rows + 1.0))
    left, right = fig.subfigures(1, 2, width_ratios=[6.6, 3.5 * cols], wspace=0.0)

    # -- the occupancy map ---------------------------------------------------------------------
    ax = left.add_subplot(projection="3d")
    shown = pts if len(pts) <= MAX_POINTS else pts[np.linspace(0, len(pts) - 1, MAX_POINTS).astype(int)]
    extent = [pts, trace, np.array([[-base_radius, -base_radius, 0.0], [base_radius, base_radius, 0.0]])]
    seen = np.concatenate([e for e in extent if len(e)])
    margin = max(3 * voxel, 0.02)
    view_lo = np.maximum(seen.min(0) - margin, lo) if len(pts) or len(trace) else lo
    view_hi = np.minimum(seen.max(0) + margin, hi) if len(pts) or len(trace) else hi
    view_hi = np.maximum(view_hi, view_lo + voxel)
    if len(shown):
        # a marker about a voxel wide on screen: the 3D box is some 250 points across its longest side
        edge = 250.0 * voxel / float((view_hi - view_lo).max())
        sc = ax.scatter(shown[:, 0], shown[:, 1], shown[:, 2], c=shown[:, 2], cmap="viridis",
                        norm=Normalize(*height_range(pts[:, 2], voxel)), marker="s",
                        s=float(np.clip(edge * edge, 1.5, 60.0)), linewidths=0, depthshade=True)
        left.colorbar(sc, ax=ax, shrink=0.5, pad=0.08, label="height z (m)")
    theta = np.linspace(0, 2 * math.pi, 73)
    ax.plot(base_radius * np.cos(theta), base_radius * np.sin(theta), np.zeros_like(theta), color="0.25", lw=2,
            label="robot base")
    if len(trace):
        thin = len(trace) > 300                    # a long series is a cloud of lines: keep it light
        ax.plot(trace[:, 0], trace[:, 1], trace[:, 2], color="#e07b00", lw=0.5 if thin else 1.2,
                alpha=0.45 if thin else 0.9, label="end effector path")
        ax.scatter(*trace[-1], color="#b34700", s=30, depthshade=False, label="end effector now")
    ax.set_xlim(view_lo[0], view_hi[0])
    ax.set_ylim(view_lo[1], view_hi[1])
    ax.set_zlim(view_lo[2], view_hi[2])
    ax.set_box_aspect(tuple(view_hi - view_lo))
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(5))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.view_init(elev=22, azim=-60)
    ax.set_title(f"occupancy: {len(pts)} occupied voxels of {voxel * 1000:g} mm", fontsize=10)
    ax.legend(loc="upper left", fontsize=8, frameon=False)

    # -- the configuration maps ----------------------------------------------------------------
    cmap = ListedColormap(STATE_COLOURS)
    bnorm = BoundaryNorm([-0.5, 0.5, 1.5, 2.5], cmap.N)
    grid = right.subplots(rows, cols, squeeze=False, sharex=True, sharey=True)
    for k, axm in enumerate(grid.ravel()):
        if k >= n_maps:
            axm.set_visible(False)
            continue
        if configurations is None or not labels:
            axm.text(0.5, 0.5, "no configurations recorded", ha="center", va="center", transform=axm.transAxes)
            axm.set_xticks([])
            axm.set_yticks([])
            axm.set_title("configuration map", fontsize=10)
            continue
        label = labels[k]
        states = configurations.states(label)
        axm.pcolormesh(configurations.yaw_edges, configurations.pitch_edges, states.T, cmap=cmap, norm=bnorm,
                       edgecolors="white", linewidth=0.3 if max(states.shape) <= 60 else 0.0)
        axm.set_xlim(configurations.yaw_range)
        axm.set_ylim(configurations.pitch_range)
        axm.set_aspect("equal")
        counts = [int((states == s).sum()) for s in (REACHABLE, BLOCKED, UNEXPLORED)]
        axm.set_title(f"stiffness {label}\n{counts[0]} reachable, {counts[1]} blocked, {counts[2]} unexplored",
                      fontsize=9)
        if k + cols >= n_maps:                     # nothing below it: its own yaw axis
            axm.set_xlabel(ALPHA_LABEL)
            axm.xaxis.set_tick_params(labelbottom=True)
        if k % cols == 0:
            axm.set_ylabel(BETA_LABEL)
    right.legend(handles=[Patch(color=c, label=n) for c, n in zip(STATE_COLOURS, ("unexplored", "reachable", "blocked"))],
                 loc="outside lower center", ncols=3, fontsize=9, frameon=False)
    fig.suptitle(title or "Spatial exploration with adaptive stiffness", fontsize=12)
    return fig
