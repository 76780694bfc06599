"""The ``plot.*`` nodes: ``plot.strain`` (a sweep at once, or live one configuration per tick) and ``plot.workspace``.

Both write PNG and SVG files (relative paths are relative to the graph file)::

    strain_map:
      type: plot.strain
      params: {path: out/strain, select: ["L*"]}
      in: {alpha: sweep.alpha, beta: sweep.beta, strains: relax.strains, labels: relax.labels}

Design: a node checks its inputs, draws with the plain functions (:func:`.strain.strain_figure`,
:func:`.workspace.workspace_figure`) and saves with :func:`.output.save_figure`; each can be used
without a graph.  ``plot.strain``'s live mode keeps a rolling history of samples and rewrites the
image at most once per ``min_interval`` (its ``tick`` expires the node when a held-back rewrite is
due); with ``background`` the drawing goes to a worker (:mod:`.background`; a process by default,
so that drawing takes no GIL from the tick, or a thread), whose failures and warnings the node
reports as its own at its next compute.

The names the nodes call (``strain_figure``, ``save_figure``, ``_clock``) are looked up in this
module, so a test can replace them here.
"""
from __future__ import annotations

import functools
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from flowgraph.node import Input, Node, Output, Param

from .background import BackgroundWriter, ProcessWriter
from .output import brief, check_formats, planned_files, resolve_path, save_figure
from .strain import angles, label_names, select_columns, strain_figure, strain_table
from .workspace import as_list, as_workspace, workspace_figure

__all__ = ["Strain", "Workspace"]

_clock = time.monotonic   # module attribute, so tests can drive the live mode's min_interval


def _draw_in_process(settings: tuple, job: tuple) -> list[str]:
    """plot.strain's drawing in a :class:`ProcessWriter` (module level: it is pickled to the worker)."""
    target, formats, title, units, shared = settings
    a, b, s, names = job
    fig = strain_figure(a, b, s, names, title=title, units=units, shared=shared, current=True)
    return save_figure(fig, Path(target), formats)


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
                       doc="live mode: render in a worker so a slow figure never holds up a tick "
                           "(the newest history is drawn; a failed write or a warning is reported at the next compute)")
    worker = Param("process", type=str, choices=("process", "thread"),
                   doc="background: a worker process (shares no GIL with the tick) or a thread")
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
        self._formats = check_formats(p["formats"])
        self._target = resolve_path(self.base_dir, p["path"])
        self._files = planned_files(self._target, self._formats)
        self._history: deque[tuple[float, float, np.ndarray]] = deque(maxlen=p["history"])
        self._labels: list[str] = []
        self._selected: Any = None
        self._pending = False
        self._last_write: float | None = None
        self.writes = 0
        self._writer: BackgroundWriter | ProcessWriter | None = None
        if p["background"] and p["worker"] == "thread":
            self._writer = BackgroundWriter(lambda job: self._render(*job, current=True), f"plot.strain {self.id}")
        elif p["background"]:
            settings = (str(self._target), self._formats, p["title"] or None, p["units"], p["shared"])
            self._writer = ProcessWriter(functools.partial(_draw_in_process, settings), f"plot.strain {self.id}")

    def compute(self, alpha: Any, beta: Any, strains: Any, labels: Any, select: Any) -> dict[str, Any]:
        if not self.params["live"]:
            a, b, s, names = strain_table(alpha, beta, strains, labels)
            if a.size == 0:
                raise ValueError("input 'alpha': no samples to plot")
            cols = select_columns(names, select)
            self._render(a, b, s[:, cols], [names[k] for k in cols], current=False)
            return {"files": self._files, "samples": int(a.size)}
        self._report_background()
        self._append(alpha, beta, strains, labels)
        select_columns(self._labels, select)   # fail now, naming the port, rather than at the next write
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
        if getattr(self, "_writer", None) is not None:
            self._writer.close()               # the last figure is on disk when the graph stops
            self._report_background()

    # -- live mode ----------------------------------------------------------------------------
    def _append(self, alpha: Any, beta: Any, strains: Any, labels: Any) -> None:
        a, b = angles(alpha, "alpha"), angles(beta, "beta")
        for port, v in (("alpha", a), ("beta", b)):
            if v.size != 1:
                raise ValueError(f"input {port!r}: live mode takes one configuration per compute "
                                 f"(a number), got {v.size} values")
        try:
            s = np.asarray(strains, dtype=float).ravel()
        except (TypeError, ValueError):
            raise ValueError(f"input 'strains': expected C numbers, got {brief(strains)}") from None
        names = label_names(labels, s.size)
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
        cols = select_columns(self._labels, self._selected)
        job = (a, b, s[:, cols], [self._labels[k] for k in cols])
        if self._writer is not None:
            self._writer.submit(job)           # a newer history replaces one not drawn yet
        else:
            self._render(*job, current=True)
        self._pending = False
        self._last_write = _clock()

    def _report_background(self) -> None:
        """The background drawings' warnings and failure since the last call, as this node's own."""
        if self._writer is None:
            return
        done = self._writer.collect(self.warn, self._target)
        if done:
            self._files = done[-1]
            self.writes += len(done)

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
        self._formats = check_formats(self.params["formats"])
        self._target = resolve_path(self.base_dir, self.params["path"])

    def compute(self, workspaces: Any) -> list[str]:
        try:
            states = [as_workspace(item, k) for k, item in enumerate(as_list(workspaces))]
        except ValueError as exc:
            raise ValueError(f"input {exc}") from None   # the messages start with 'workspaces'
        fig = workspace_figure(states, title=self.params["title"] or None)
        return save_figure(fig, self._target, self._formats)
