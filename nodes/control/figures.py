"""``control.force_plot``: the paper's "Applied force and movements over time", from adaptive_stiffness's history.

:func:`force_time_figure` draws the tendon (cable) forces over time, one colour per tendon (the
free model's prediction solid, the measured one dashed), the contact intervals shaded, and the
pretension command (mm) on a second axis; below it, when the history has distances, the IR
distance over time with the same shading (the "movements").  It is a plain function on a
:func:`~flowgraph_nodes.plot.output.new_figure` (no pyplot), usable without a graph::

    from flowgraph_nodes.control.figures import force_time_figure
    from flowgraph_nodes.plot.output import save_figure
    save_figure(force_time_figure(history), "out/force_time", ["png"])

The node keeps the newest history it is given and writes the image when it first has one, then at
most once every ``every`` seconds of ticks (the sum of the ticks' dt), and at close; with
``background`` the drawing runs in a worker process
(:class:`~flowgraph_nodes.plot.background.ProcessWriter`), so a figure never holds up a tick.
"""
from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from flowgraph.node import Input, Node, Output, Param

from ..plot.background import FigureOutput
from ..plot.output import new_figure, save_figure

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["ForcePlot", "contact_intervals", "force_time_figure"]


def contact_intervals(time: Sequence[float], contact: Sequence[bool]) -> list[tuple[float, float]]:
    """The (start, end) times of each run of contact samples; a run lasts until the next sample's time.

    >>> contact_intervals([0, 1, 2, 3, 4], [False, True, True, False, True])
    [(1.0, 3.0), (4.0, 4.0)]
    """
    t = np.asarray(time, float)
    c = np.asarray(contact, bool)
    out = []
    k, n = 0, len(t)
    while k < n:
        if c[k]:
            j = k
            while j + 1 < n and c[j + 1]:
                j += 1
            out.append((float(t[k]), float(t[j + 1] if j + 1 < n else t[j])))
            k = j + 1
        else:
            k += 1
    return out


def _history_arrays(history: Any) -> dict[str, np.ndarray]:
    """The history's columns as arrays, checked: 'time' (K), and what else there is of K rows."""
    if not isinstance(history, Mapping):
        raise ValueError(f"input 'history': expected the dict of control.adaptive_stiffness's history, "
                         f"got {type(history).__name__}")
    if "time" not in history:
        raise ValueError("input 'history': it has no 'time' column")
    try:
        out = {str(k): np.asarray(v, float if k != "contact" else bool) for k, v in history.items()}
    except (TypeError, ValueError) as exc:
        raise ValueError(f"input 'history': a column is not numbers ({exc})") from None
    k = out["time"].shape[0] if out["time"].ndim == 1 else -1
    for name, v in out.items():
        if v.ndim == 0 or v.shape[0] != k:
            raise ValueError(f"input 'history': column {name!r} has {v.shape[0] if v.ndim else 0} rows, "
                             f"'time' has {k}")
    return out


def force_time_figure(history: Mapping[str, Any], labels: Sequence[str] | None = None, *,
                      title: str | None = "Tendon forces over time") -> "Figure":
    """The force-over-time figure of a ``control.adaptive_stiffness`` history (see the module docstring).

    ``labels`` names the tendons (default L1, L2, ...).  Columns it uses, all optional but
    ``time``: ``tensions_model`` and ``tensions_measured`` (K x N, N), ``contact`` (K),
    ``pretension`` and ``target`` (K, m), ``distance`` (K, m).
    """
    h = _history_arrays(history)
    t = h["time"]
    tension_cols = [c for c in ("tensions_model", "tensions_measured") if c in h and h[c].ndim == 2 and h[c].shape[1]]
    n = max((h[c].shape[1] for c in tension_cols), default=0)
    names = list(labels) if labels else [f"L{k + 1}" for k in range(n)]
    if len(names) < n:
        names += [f"L{k + 1}" for k in range(len(names), n)]
    distance = h.get("distance")
    show_distance = distance is not None and distance.ndim == 1 and bool(np.any(np.isfinite(distance) & (distance > 0)))

    fig = new_figure(7.5, 5.2 if show_distance else 3.8)
    if show_distance:
        ax, ax_d = fig.subplots(2, 1, sharex=True, height_ratios=[2.2, 1])
    else:
        ax, ax_d = fig.subplots(1, 1), None
    spans = contact_intervals(t, h["contact"]) if "contact" in h else []
    for a in (ax, ax_d):
        if a is None:
            continue
        for k, (t0, t1) in enumerate(spans):
            a.axvspan(t0, t1, color="tab:red", alpha=0.13, lw=0, label="contact" if (k == 0 and a is ax) else None)

    colours = [f"C{k % 10}" for k in range(n)]
    for col, style, suffix in (("tensions_model", "-", "model"), ("tensions_measured", "--", "measured")):
        if col not in tension_cols:
            continue
        values = h[col]
        for j in range(values.shape[1]):
            if not np.any(np.isfinite(values[:, j])):
                continue
            ax.plot(t, values[:, j], style, color=colours[j], lw=1.6 if style == "-" else 1.3,
                    label=f"{names[j]} {suffix}")
    ax.set_ylabel("tendon force (N)")
    ax.grid(True, alpha=0.3)
    if t.size:
        ax.set_xlim(float(t[0]), float(t[-1]) if t[-1] > t[0] else float(t[0]) + 1.0)

    handles, texts = ax.get_legend_handles_labels()
    if "pretension" in h:
        ax_p = ax.twinx()
        ax_p.plot(t, 1000 * h["pretension"], color="black", lw=1.8, label="pretension (command)")
        if "target" in h:
            ax_p.plot(t, 1000 * h["target"], color="black", lw=0.9, ls=":", label="pretension (state)")
        ax_p.set_ylabel("pretension (mm)")
        lo = np.nanmin(1000 * h["pretension"]) if t.size else 0.0
        hi = np.nanmax(1000 * h["pretension"]) if t.size else 1.0
        if "target" in h and t.size:
            lo, hi = min(lo, np.nanmin(1000 * h["target"])), max(hi, np.nanmax(1000 * h["target"]))
        if math.isfinite(lo) and math.isfinite(hi):
            pad = max(0.08 * (hi - lo), 0.5)
            ax_p.set_ylim(min(0.0, lo - pad), hi + pad)
        more_h, more_t = ax_p.get_legend_handles_labels()
        handles, texts = handles + more_h, texts + more_t
    if handles:
        # two rows, column by column: each tendon's model over its measured, then contact over pretension
        by = dict(zip(texts, handles))
        order = [f"{names[j]} {kind}" for j in range(n) for kind in ("model", "measured")]
        order = [k for k in order if k in by] + [k for k in texts if k not in order]
        rows = 2 if len(order) > 4 else 1
        fig.legend([by[k] for k in order], order, loc="outside lower center", fontsize=7.5,
                   ncol=max(1, math.ceil(len(order) / rows)), frameon=False)

    bottom = ax
    if ax_d is not None:
        ax_d.plot(t, np.where(distance > 0, 1000 * distance, np.nan), color="tab:gray", lw=1.3)
        ax_d.set_ylabel("IR distance (mm)")
        ax_d.grid(True, alpha=0.3)
        bottom = ax_d
    bottom.set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    return fig


def _draw(target: str, formats: list[str], job: tuple, *, title: str | None) -> list[str]:
    """Draw and save the figure, here or in the node's worker (module level: it is pickled to the worker)."""
    history, labels = job
    return save_figure(force_time_figure(history, labels, title=title), Path(target), formats)


class ForcePlot(Node):
    """The tendon forces over time, contact shaded, pretension on a second axis (the paper's force-over-time figure).

    ``history`` is ``control.adaptive_stiffness``'s.  The image is written when the node first has
    a history, then at most once every ``every`` seconds of ticks, and at close (see
    :mod:`flowgraph_nodes.control.figures`).
    """

    type_name = "control.force_plot"
    path = Param(type=str, doc="image file without or with suffix (relative to the graph file)")
    formats = Param(["png"], type=list[str], doc="image formats, one file each")
    title = Param("Tendon forces over time", type=str, doc="figure title ('' for none)")
    every = Param(5.0, type=float, unit="s", doc="at most one rewrite per this many seconds of ticks")
    background = Param(False, type=bool, doc="draw in a worker process, so a figure never holds up a tick (a live "
                                             "loop wants this: a drawing takes 0.2 to 1 s)")
    history = Input(access="list", type=dict, doc="control.adaptive_stiffness's history")
    labels = Input(None, access="list", doc="tendon names (default L1, L2, ...)")
    files = Output(type=list[str], doc="absolute paths of the images (to be written until the first write)")
    writes = Output(type=int, doc="images written so far (background: drawings finished)")

    def setup(self) -> None:
        p = self.params
        if not p["every"] >= 0:
            raise ValueError(f"param 'every': must be >= 0 s, got {p['every']}")
        self._out = FigureOutput(self, functools.partial(_draw, title=p["title"] or None),
                                 f"control.force_plot {self.id}")
        self._job: tuple | None = None
        self._pending = False
        self._since: float | None = None       # seconds of ticks since the last write (None: never written)

    def tick(self, dt: float) -> bool:
        if self._since is not None and math.isfinite(dt) and dt > 0:
            self._since += dt
        return self._due()

    def compute(self, history: Any, labels: Any) -> dict[str, Any]:
        self._out.collect()
        _history_arrays(history)                  # fail now, naming the port
        names = None if labels is None else [str(v) for v in (labels if isinstance(labels, (list, tuple, np.ndarray))
                                                               else [labels])]
        self._job = (history, names)
        self._pending = True
        if self._since is None or self._due():
            self._flush()
        return {"files": self._out.files, "writes": self._out.writes}

    def close(self) -> None:
        if getattr(self, "_pending", False) and self._job is not None:
            self._flush()
        if getattr(self, "_out", None) is not None:
            self._out.close()

    def _due(self) -> bool:
        return self._pending and self._since is not None and self._since >= self.params["every"]

    def _flush(self) -> None:
        assert self._job is not None
        self._out.write(self._job)
        self._pending = False
        self._since = 0.0
