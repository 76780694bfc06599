"""``control.thermal_plot``: the thermal tracking figure (the paper's tracking results) of a thermal_track run.

:func:`thermal_figure` draws, from a series of readings (time, the pose reached, the IR
temperature, the tracker's mode and, when known, the angle between the sensor axis and the target):

* left: the readings over yaw and pitch as a scatter coloured by temperature (colour bar in
  degC), the path reached as a thin line, the warmest reading marked (a star) and the tracked
  centre marked (a ring: the mean pose over the last ``window`` seconds spent tracking);
* right, top: the temperature by time, the tracker's modes as shaded bands (scan, approach,
  track, lost);
* right, bottom (when an off-axis angle was given): that angle by time, the same bands, its mean
  over the final ``window`` seconds in the panel's title and drawn as a dashed segment.

The legend is below the panels, clear of the data.  It is a plain function on a
:func:`~flowgraph_nodes.plot.output.new_figure` (no pyplot), usable without a graph::

    from flowgraph_nodes.control.thermal_plot import thermal_figure
    from flowgraph_nodes.plot.output import save_figure
    save_figure(thermal_figure(series), "out/thermal_track", ["png"])

The node appends one sample per compute (a reading whose temperature, yaw or pitch is missing or
not finite is skipped; a missing off-axis angle is a gap), keeps the newest ``max_samples``, and
writes the image at its first sample, then at most once every ``every`` seconds of time (the
``time`` input while it is finite and increasing, else the ticks' dt), and at close; with
``background`` the drawing runs in a worker process
(:class:`~flowgraph_nodes.plot.background.ProcessWriter`), so a figure never holds up a tick.

>>> mode_intervals([0, 1, 2, 3, 4], ["scan", "scan", "approach", "track", "track"])
[('scan', 0.0, 2.0), ('approach', 2.0, 3.0), ('track', 3.0, 4.0)]
"""
from __future__ import annotations

import functools
import math
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from flowgraph.node import Input, Node, Output, Param

from ..plot.background import FigureOutput
from ..plot.output import new_figure, save_figure
from ..plot.strain import ALPHA_LABEL, BETA_LABEL
from ._readings import Clock, brief, number

if TYPE_CHECKING:   # typing only: importing matplotlib costs a few hundred ms
    from matplotlib.figure import Figure

__all__ = ["ThermalPlot", "mode_intervals", "thermal_figure"]

#: the tracker's modes, in the legend's order, with their band colours
MODE_COLOURS = {"scan": "tab:blue", "approach": "tab:orange", "track": "tab:green", "lost": "tab:red"}
_OTHER_COLOUR = "0.6"
_BAND_ALPHA = 0.14
_T_MIN, _T_MAX = -273.15, 10000.0
_MAX_DRAWN = 20000          # points per scatter or line; more are thinned evenly (the warmest kept)


def mode_intervals(time: Sequence[float], mode: Sequence[str]) -> list[tuple[str, float, float]]:
    """(mode, start, end) of each run of one mode; a run lasts until the next run's first sample.

    >>> mode_intervals([0.0, 0.5, 1.0], ["track", "lost", "lost"])
    [('track', 0.0, 0.5), ('lost', 0.5, 1.0)]
    >>> mode_intervals([], [])
    []
    """
    t = np.asarray(time, float).ravel()
    m = [str(v) for v in mode]
    out: list[tuple[str, float, float]] = []
    k, n = 0, min(t.size, len(m))
    while k < n:
        j = k
        while j + 1 < n and m[j + 1] == m[k]:
            j += 1
        out.append((m[k], float(t[k]), float(t[j + 1] if j + 1 < n else t[j])))
        k = j + 1
    return out


def _series(series: Mapping[str, Any]) -> dict[str, Any]:
    """The series' columns as arrays of one length; ValueError naming a column that is not."""
    if "time" not in series:
        raise ValueError("series: no 'time' column")
    t = np.asarray(series["time"], float).ravel()
    n = t.size
    out: dict[str, Any] = {"time": t}
    for name in ("yaw", "pitch", "temperature", "off_axis"):
        v = np.asarray(series[name], float).ravel() if name in series and series[name] is not None \
            else np.full(n, np.nan)
        if v.size != n:
            raise ValueError(f"series[{name!r}]: {v.size} values for {n} times")
        out[name] = v
    mode = [str(v) for v in series.get("mode", [""] * n)]
    if len(mode) != n:
        raise ValueError(f"series['mode']: {len(mode)} values for {n} times")
    out["mode"] = mode
    return out


def _thinned(n: int, keep: int | None = None) -> np.ndarray:
    """Indices of at most _MAX_DRAWN of n samples, evenly spaced, with ``keep`` among them."""
    if n <= _MAX_DRAWN:
        return np.arange(n)
    idx = np.unique(np.linspace(0, n - 1, _MAX_DRAWN).round().astype(int))
    return np.union1d(idx, [keep]) if keep is not None else idx


def _tracked_centre(t: np.ndarray, mode: list[str], yaw: np.ndarray, pitch: np.ndarray,
                    window: float) -> tuple[float, float] | None:
    """The mean pose over the last ``window`` seconds of the last run in track mode (None: never tracked)."""
    runs = [(s, e) for m, s, e in mode_intervals(t, mode) if m == "track"]
    if not runs:
        return None
    start, _ = runs[-1]
    in_run = np.array([m == "track" for m in mode]) & (t >= start)
    last = t[in_run].max()
    sel = in_run & (t >= last - window) & np.isfinite(yaw) & np.isfinite(pitch)
    if not np.any(sel):
        return None
    return float(yaw[sel].mean()), float(pitch[sel].mean())


def thermal_figure(series: Mapping[str, Any], *, title: str | None = "Thermal tracking",
                   window: float = 1.0) -> "Figure":
    """The thermal tracking figure of a series of readings (see the module docstring).

    Parameters
    ----------
    series
        Arrays of one length: ``time`` (s), ``yaw`` and ``pitch`` (deg, the pose reached),
        ``temperature`` (degC), ``mode`` (str: scan, approach, track or lost; others are shaded
        grey), optional ``off_axis`` (deg; NaN is a gap, all NaN or missing: no lower panel).
    title
        The figure's title (None or '' for none).
    window
        Seconds: the tracked centre is the mean pose over the last ``window`` seconds in track
        mode, the off-axis angle's final mean over the series' last ``window`` seconds.

    Raises
    ------
    ValueError
        No ``time``, or a column of another length.

    Examples
    --------
    >>> t = np.linspace(0.0, 6.0, 61)
    >>> series = {"time": t, "yaw": 10 * np.cos(t), "pitch": 10 * np.sin(t), "temperature": 25 + np.cos(t),
    ...           "mode": ["scan"] * 30 + ["track"] * 31, "off_axis": 3 + np.sin(t)}
    >>> fig = thermal_figure(series)
    >>> [ax.get_ylabel() for ax in fig.axes]
    ['pitch beta (deg)', 'temperature (°C)', 'off axis (deg)', 'temperature (°C)']
    """
    s = _series(series)
    t, yaw, pitch, temp, off, mode = s["time"], s["yaw"], s["pitch"], s["temperature"], s["off_axis"], s["mode"]
    n = t.size
    show_off = bool(np.any(np.isfinite(off)))

    fig = new_figure(12.0, 6.2)
    grid = fig.add_gridspec(2 if show_off else 1, 2, width_ratios=[1.0, 1.25],
                            height_ratios=[1.0, 0.75] if show_off else None)
    ax_map = fig.add_subplot(grid[:, 0])
    ax_t = fig.add_subplot(grid[0, 1])
    ax_o = fig.add_subplot(grid[1, 1], sharex=ax_t) if show_off else None

    # --- left: the readings over the poses reached
    finite = np.isfinite(temp) & np.isfinite(yaw) & np.isfinite(pitch)
    best = int(np.flatnonzero(finite)[np.argmax(temp[finite])]) if np.any(finite) else None
    handles: list[Any] = []
    if n:
        idx = _thinned(n, best)
        path, = ax_map.plot(yaw[idx], pitch[idx], color="0.2", lw=0.6, alpha=0.55, zorder=2, label="path reached")
        handles.append(path)
        shown = idx[finite[idx]]
        if shown.size:
            points = ax_map.scatter(yaw[shown], pitch[shown], c=temp[shown], cmap="inferno", s=10, lw=0,
                                    zorder=3, rasterized=shown.size > 5000)
            bar = fig.colorbar(points, ax=ax_map, shrink=0.85, pad=0.02)
            bar.set_label("temperature (°C)")
    if best is not None:
        star, = ax_map.plot(yaw[best], pitch[best], marker="*", ms=17, color="tab:cyan", mec="black", mew=0.9,
                            ls="none", zorder=5,
                            label=f"warmest reading: {temp[best]:.2f} °C at ({yaw[best]:.1f}, {pitch[best]:.1f}) deg")
        handles.append(star)
    centre = _tracked_centre(t, mode, yaw, pitch, window)
    if centre is not None:
        ring, = ax_map.plot(*centre, marker="o", ms=15, mfc="none", mec="tab:green", mew=2.4, ls="none",
                             zorder=6, label=f"tracked centre (mean pose, last {window:g} s of tracking): "
                                             f"({centre[0]:.1f}, {centre[1]:.1f}) deg")
        handles.append(ring)
    ax_map.set_xlabel(ALPHA_LABEL)
    ax_map.set_ylabel(BETA_LABEL)
    ax_map.set_title("IR readings over the pose reached", fontsize=11)
    ax_map.set_aspect("equal", adjustable="datalim")
    ax_map.grid(True, alpha=0.3)

    # --- right: by time, with the modes shaded
    spans = mode_intervals(t, mode)
    seen: dict[str, Any] = {}
    for a in (ax_t, ax_o):
        if a is None:
            continue
        for m, t0, t1 in spans:
            if not m:
                continue
            band = a.axvspan(t0, t1, color=MODE_COLOURS.get(m, _OTHER_COLOUR), alpha=_BAND_ALPHA, lw=0, zorder=0)
            seen.setdefault(m, band)
    ax_t.plot(t, temp, color="0.1", lw=1.2)
    hottest = f" (warmest {temp[best]:.2f} °C)" if best is not None else ""
    ax_t.set_title(f"IR temperature by time{hottest}", fontsize=11)
    ax_t.set_ylabel("temperature (°C)")
    ax_t.grid(True, alpha=0.3)
    if n:
        ax_t.set_xlim(float(t[0]), float(t[-1]) if t[-1] > t[0] else float(t[0]) + 1.0)
    bottom = ax_t
    if ax_o is not None:
        ax_o.plot(t, off, color="tab:purple", lw=1.2)
        last = (t >= t[-1] - window) & np.isfinite(off)
        if np.any(last):
            mean = float(off[last].mean())
            ax_o.axhline(mean, color="black", lw=0.8, ls=":", zorder=3)
            ax_o.plot([max(t[0], t[-1] - window), t[-1]], [mean, mean], color="black", lw=3.0,
                      solid_capstyle="butt", zorder=4)
            ax_o.set_title(f"angle off the target (mean over the final {window:g} s: {mean:.2f} deg)", fontsize=11)
        else:
            ax_o.set_title("angle off the target", fontsize=11)
        ax_o.set_ylabel("off axis (deg)")
        if np.nanmin(off) >= 0:
            ax_o.set_ylim(bottom=0.0)
        ax_o.grid(True, alpha=0.3)
        ax_t.tick_params(labelbottom=False)
        bottom = ax_o
    bottom.set_xlabel("time (s)")

    # the legends under the panels, clear of the data: the marks of the map on the left, the modes on the right
    if handles:
        fig.legend(handles, [h.get_label() for h in handles], loc="outside lower left", fontsize=8.5, frameon=False,
                   ncol=1)
    order = [m for m in MODE_COLOURS if m in seen] + [m for m in seen if m not in MODE_COLOURS]
    if order:
        fig.legend([seen[m] for m in order], order, loc="outside lower right", fontsize=8.5, frameon=False,
                   ncol=len(order), title="tracker mode", title_fontsize=8.5)
    if title:
        fig.suptitle(title, fontsize=12)
    return fig


def _draw(target: str, formats: list[str], job: Mapping[str, Any], *, title: str | None,
          window: float) -> list[str]:
    """Draw and save the figure, here or in the node's worker (module level: it is pickled to the worker)."""
    return save_figure(thermal_figure(job, title=title, window=window), Path(target), formats)


def _mode(value: Any, port: str) -> str:
    """The mode as a string ('' when missing); ValueError naming the port for anything else."""
    if value is None:
        return ""
    if isinstance(value, (list, tuple, np.ndarray)) and np.size(value) == 1:
        value = np.asarray(value, dtype=object).ravel()[0]
    if isinstance(value, (str, np.str_)):
        return str(value)
    raise ValueError(f"input '{port}': expected the tracker's mode (scan, approach, track or lost), got {brief(value)}")


def _list_input(doc: str, unit: str | None = None, type: Any = float, default: Any = None) -> Input:
    return Input(default, type=type, unit=unit, access="list", doc=doc)


class ThermalPlot(Node):
    """The thermal tracking figure: readings over yaw and pitch, temperature and off-axis angle by time, modes shaded.

    Each compute adds a sample (a reading without a finite temperature, yaw or pitch is skipped).
    The image is written at the first sample, then at most once every ``every`` seconds of time,
    and at close (see :mod:`flowgraph_nodes.control.thermal_plot`).
    """

    type_name = "control.thermal_plot"
    path = Param(type=str, doc="image file without or with suffix (relative to the graph file)")
    formats = Param(["png"], type=list[str], doc="image formats, one file each")
    title = Param("Thermal tracking", type=str, doc="figure title ('' for none)")
    every = Param(5.0, type=float, unit="s", doc="at most one rewrite per this many seconds of time")
    background = Param(False, type=bool, doc="draw in a worker process, so a figure never holds up a tick (a live "
                                             "loop wants this: a drawing takes 0.2 to 1 s)")
    window = Param(1.0, type=float, unit="s", doc="the tracked centre's and the final off-axis mean's time span")
    max_samples = Param(100_000, type=int, doc="the newest samples kept (older ones are dropped)")

    time = _list_input("time of the reading; default: the sum of the ticks' dt", "s")
    yaw = _list_input("the yaw reached", "deg")
    pitch = _list_input("the pitch reached", "deg")
    temperature = _list_input("the IR thermometer's object temperature", "degC")
    mode = _list_input("control.thermal_track's mode: scan, approach, track or lost", type=str)
    off_axis = _list_input("the angle between the sensor axis and the target (optional)", "deg")

    files = Output(type=list[str], doc="absolute paths of the images (to be written until the first write)")
    writes = Output(type=int, doc="images written so far (background: drawings finished)")

    def setup(self) -> None:
        p = self.params
        if not p["every"] >= 0:
            raise ValueError(f"param 'every': must be >= 0 s, got {p['every']}")
        if not 0 < p["window"] < math.inf:
            raise ValueError(f"param 'window': must be a number of seconds > 0, got {p['window']}")
        if p["max_samples"] < 1:
            raise ValueError(f"param 'max_samples': must be >= 1, got {p['max_samples']}")
        self._out = FigureOutput(self, functools.partial(_draw, title=p["title"] or None, window=p["window"]),
                                 f"control.thermal_plot {self.id}")
        self._clock = Clock()
        self._samples: deque[tuple[float, float, float, float, str, float]] = deque(maxlen=p["max_samples"])
        self._pending = False
        self._written_at: float | None = None     # the clock's time at the last write (None: never written)
        self._idle = 0.0                          # seconds of ticks since the last compute
        self._woken = False                       # tick() expired the node to write a pending figure
        self._last: tuple | None = None

    def tick(self, dt: float) -> bool:
        self._clock.tick(dt)
        if math.isfinite(dt) and dt > 0:
            self._idle += dt
        # the inputs stopped changing with a sample not drawn: run once to write it
        self._woken = self._pending and self._idle >= self.params["every"]
        return self._woken

    def compute(self, time: Any, yaw: Any, pitch: Any, temperature: Any, mode: Any,
                off_axis: Any) -> dict[str, Any]:
        self._out.collect()
        t_in = number(time, "time")
        ya = number(yaw, "yaw")
        pi = number(pitch, "pitch")
        T = number(temperature, "temperature")
        m = _mode(mode, "mode")
        off = number(off_axis, "off_axis")
        woken, self._woken, self._idle = self._woken, False, 0.0
        key = (t_in, ya, pi, T, m, off)
        if woken and key == self._last:             # expired by tick() alone: nothing new, write what is pending
            if self._pending:
                self._flush()
            return {"files": self._out.files, "writes": self._out.writes}
        self._last = key
        _, now = self._clock.step(t_in)
        if (T is not None and _T_MIN <= T <= _T_MAX and ya is not None and pi is not None
                and math.isfinite(ya) and math.isfinite(pi)):
            self._samples.append((now, ya, pi, T, m, off if off is not None and math.isfinite(off) else math.nan))
            self._pending = True
        every = self.params["every"]
        if self._pending and (self._written_at is None or woken
                              or now - self._written_at >= every - 1e-9 * max(1.0, every)):   # sums of dt round
            self._flush()
        return {"files": self._out.files, "writes": self._out.writes}

    def close(self) -> None:
        if getattr(self, "_pending", False):
            self._flush()
        if getattr(self, "_out", None) is not None:
            self._out.close()

    def _series(self) -> dict[str, Any]:
        columns = list(zip(*self._samples)) if self._samples else [()] * 6
        t, ya, pi, T, m, off = columns
        return {"time": np.array(t, float), "yaw": np.array(ya, float), "pitch": np.array(pi, float),
                "temperature": np.array(T, float), "mode": list(m), "off_axis": np.array(off, float)}

    def _flush(self) -> None:
        self._out.write(self._series())
        self._pending = False
        self._written_at = self._clock.now if self._clock.now is not None else 0.0
