"""The desired-versus-actual figure: yaw and pitch by time, and their deviation below.

The authors' published runs (the ``yawAngByTime`` and ``pitchAngByTime`` figures of the
model-free-robotics repository) draw the robot's angle in degrees against time, one panel for yaw
and one for pitch, the actual motion against the commanded angle.  :func:`trajectory_figure` keeps
that form and adds what a tracking experiment needs:

* top row: yaw (left) and pitch (right) by time, the desired trajectory dashed, the actual one
  solid, and the command (the corrected one, when ``control.correct`` sends one) dotted;
* bottom row, on the same time axis: the deviation, desired - actual, with its RMS and maximum;
* laps of a repeating trajectory as faint vertical lines, each lap's RMS written above it (up to
  twelve laps), so the correction's effect lap by lap reads off the figure.

matplotlib is imported only when a figure is made (through :func:`..plot.output.new_figure`, an Agg
canvas of its own: no pyplot, any thread).

Examples
--------
>>> import numpy as np
>>> t = np.linspace(0.0, 4.0, 81)
>>> series = {"time": t, "lap": (t // 2).astype(float), "desired_yaw": 10 * np.cos(np.pi * t),
...           "desired_pitch": 10 * np.sin(np.pi * t), "actual_yaw": 8 * np.cos(np.pi * t) + 2,
...           "actual_pitch": 8 * np.sin(np.pi * t) + 2}
>>> fig = trajectory_figure(series)
>>> [ax.get_ylabel() for ax in fig.axes]
['yaw alpha (deg)', 'pitch beta (deg)', 'deviation (deg)', 'deviation (deg)']
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from ..plot.output import new_figure
from ..plot.strain import ALPHA_LABEL, BETA_LABEL

if TYPE_CHECKING:   # typing only: importing matplotlib costs a few hundred ms
    from matplotlib.figure import Figure

__all__ = ["trajectory_figure"]

_DESIRED = dict(color="0.1", linestyle=(0, (5, 3)), linewidth=1.3, label="desired", zorder=3)
_ACTUAL = dict(color="tab:blue", linewidth=1.8, label="actual")
_COMMAND = dict(color="tab:green", linestyle=":", linewidth=1.4, label="command (corrected)")
_ERROR = dict(color="tab:red", linewidth=1.3)
_MAX_LAP_LABELS = 12


def _column(series: Mapping[str, Any], name: str, n: int) -> np.ndarray:
    if name not in series:
        return np.full(n, np.nan)
    v = np.asarray(series[name], dtype=float).ravel()
    if v.size != n:
        raise ValueError(f"series[{name!r}]: {v.size} values for {n} times")
    return v


def _rms(e: np.ndarray) -> float:
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e * e))) if e.size else math.nan


def _lap_spans(time: np.ndarray, lap: np.ndarray) -> list[tuple[float, float, int, bool]]:
    """(start, end, lap, whole) of each run of one lap value in the series; ``whole`` is false for a last
    lap that has run less than half as long as the one before (it has only begun)."""
    if time.size == 0:
        return []
    change = np.flatnonzero(np.diff(lap) != 0) + 1
    bounds = [0, *change.tolist(), time.size]
    out = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        end = time[b] if b < time.size else time[-1]
        out.append((float(time[a]), float(end), int(lap[a]) if np.isfinite(lap[a]) else 0, True))
    if len(out) > 1:
        s, e, k, _ = out[-1]
        if e - s < 0.5 * (out[-2][1] - out[-2][0]):
            out[-1] = (s, e, k, False)
    return out


def _in_span(t: np.ndarray, start: float, end: float, last: bool) -> np.ndarray:
    return (t >= start) & ((t <= end) if last else (t < end))


def trajectory_figure(series: Mapping[str, Any], *, title: str | None = None,
                      lap_rms: Sequence[float] | None = None) -> "Figure":
    """Yaw and pitch by time, desired against actual, with the deviation (desired - actual) below.

    Parameters
    ----------
    series
        Arrays of one length: ``time`` (s), ``desired_yaw``, ``desired_pitch``, ``actual_yaw``,
        ``actual_pitch`` (deg); optional ``lap`` (a repeating trajectory's lap of each sample),
        ``error_yaw``, ``error_pitch`` (default: desired - actual), ``command_yaw``,
        ``command_pitch`` (drawn when finite somewhere).  NaN is a gap.
    title
        The figure's title; default ``Desired vs actual trajectory`` with the RMS and maximum.
    lap_rms
        The RMS of the error's norm per lap, shown in the title (first and last lap); default:
        computed from the series.

    Raises
    ------
    ValueError
        A column of another length than ``time``, or no ``time``.
    """
    if "time" not in series:
        raise ValueError("series: no 'time' column")
    t = np.asarray(series["time"], dtype=float).ravel()
    n = t.size
    dy, dp = _column(series, "desired_yaw", n), _column(series, "desired_pitch", n)
    ay, ap = _column(series, "actual_yaw", n), _column(series, "actual_pitch", n)
    ey = _column(series, "error_yaw", n) if "error_yaw" in series else dy - ay
    ep = _column(series, "error_pitch", n) if "error_pitch" in series else dp - ap
    cy, cp = _column(series, "command_yaw", n), _column(series, "command_pitch", n)
    lap = _column(series, "lap", n) if "lap" in series else np.zeros(n)
    laps = _lap_spans(t, lap)

    fig = new_figure(12.0, 7.0)
    grid = fig.add_gridspec(2, 2, height_ratios=[2.2, 1.0])
    top = [fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1])]
    bottom = [fig.add_subplot(grid[1, 0], sharex=top[0]), fig.add_subplot(grid[1, 1], sharex=top[1])]
    norm = np.hypot(ey, ep)
    for k, (name, label, d, a, c, e) in enumerate((("Yaw", ALPHA_LABEL, dy, ay, cy, ey),
                                                    ("Pitch", BETA_LABEL, dp, ap, cp, ep))):
        ax, bx = top[k], bottom[k]
        ax.plot(t, d, **_DESIRED)
        if np.any(np.isfinite(c)):
            ax.plot(t, c, **_COMMAND)
        ax.plot(t, a, **_ACTUAL)
        ax.set_title(f"{name} by time: desired vs actual", fontsize=11)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.35)
        ax.tick_params(labelbottom=False)
        bx.axhline(0.0, color="0.4", linewidth=0.8)
        bx.plot(t, e, **_ERROR)
        finite = e[np.isfinite(e)]
        peak = float(np.max(np.abs(finite))) if finite.size else math.nan
        bx.set_title(f"{name.lower()} deviation, desired - actual (RMS {_rms(e):.3g} deg, max {peak:.3g} deg)",
                     fontsize=10)
        bx.set_ylabel("deviation (deg)")
        bx.set_xlabel("time (s)")
        bx.grid(True, alpha=0.35)
        if len(laps) > 1:
            for start, _, _, _ in laps[1:]:
                for axis in (ax, bx):
                    axis.axvline(start, color="0.55", linewidth=0.8, linestyle=":", zorder=0)
            if sum(whole for *_, whole in laps) <= _MAX_LAP_LABELS:
                lo, hi = bx.get_ylim()
                span = max(hi - lo, 1e-9)
                bx.set_ylim(lo, hi + 0.4 * span)        # room for the per-lap labels above the curve
                for i, (start, end, number, whole) in enumerate(laps):
                    rms = _rms(e[_in_span(t, start, end, i == len(laps) - 1)])
                    if whole and math.isfinite(rms):
                        bx.text(0.5 * (start + end), hi + 0.1 * span, f"lap {number}\nRMS {rms:.2g}°",
                                ha="center", va="bottom", fontsize=7.5, color="0.25", linespacing=1.1)
        if n:
            ax.set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1.0)
    handles, labels = top[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=9.5, frameon=False)
    if title is None:
        if lap_rms is not None:
            per_lap = list(lap_rms)
            if len(per_lap) == len(laps) and len(laps) > 1 and not laps[-1][3]:
                per_lap = per_lap[:-1]                 # the last lap has only begun
        else:
            per_lap = [_rms(norm[_in_span(t, s, e2, i == len(laps) - 1)])
                       for i, (s, e2, _, whole) in enumerate(laps) if whole]
        per_lap = [v for v in per_lap if math.isfinite(v)]
        finite = norm[np.isfinite(norm)]
        title = (f"Desired vs actual trajectory: RMS deviation {_rms(norm):.3g} deg, "
                 f"max {float(np.max(finite)) if finite.size else math.nan:.3g} deg")
        if len(per_lap) > 1:
            title += f"; first lap {per_lap[0]:.3g} deg, last lap {per_lap[-1]:.3g} deg"
    fig.suptitle(title, fontsize=12)
    return fig
